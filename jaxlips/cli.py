"""The ``jaxlips`` command line: one console script with subcommands.

Each subcommand lives with the package that implements it and registers itself through an
``add_parser(subparsers)`` function that sets ``func`` on its parser; ``main`` turns the errors a
user can act on into a one-line message and a non-zero exit status, with no traceback.
"""

from __future__ import annotations

import argparse
import os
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


def _quiet_opencv() -> None:
    """Silence OpenCV's own log lines (``[ WARN:0@0.3] global cap.cpp:...``): the command line
    reports what went wrong itself, on one line. The variable is read when cv2 is first imported;
    where it already is (a caller imported it), its log level is set directly."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:
        try:
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
        except AttributeError:  # pragma: no cover - builds without cv2.utils.logging
            pass


def main(argv: Sequence[str] | None = None) -> int:
    _quiet_opencv()
    parser = build_parser()
    _quiet_opencv()  # building the parsers may have imported cv2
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
