"""The ``jaxlips`` command line: one console script with subcommands.

Each subcommand lives with the package that implements it and registers itself through an
``add_parser(subparsers)`` function that sets ``func`` on its parser; ``main`` turns the errors a
user can act on into a one-line message and a non-zero exit status, with no traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

__all__ = ["main"]


def _user_errors() -> tuple[type[BaseException], ...]:
    from .errors import JaxlipsError

    errors: list[type[BaseException]] = [JaxlipsError, OSError]
    try:
        from analysis import AnalysisError

        errors.append(AnalysisError)
    except ImportError:  # pragma: no cover - analysis is part of the same distribution
        pass
    return tuple(errors)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxlips",
        description="Differentiable sticky-lip simulation, video mouth-opening analysis and fitting.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    from .commands import register_all

    register_all(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except _user_errors() as exc:
        print(f"jaxlips {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jaxlips {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
