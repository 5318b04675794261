"""The ``jaxlips`` command line: one console script with subcommands, one module each.

:data:`COMMANDS` is the static table of subcommands: each module's ``add_parser(subparsers)`` adds
its parser and sets ``func`` on it. Only the command line imports all three packages (``jaxlips``,
``analysis``, ``fitting``), and each subcommand imports the heavy parts (jax, OpenCV, matplotlib)
only when it runs, so ``--help`` is fast. :func:`main` turns the errors a user can act on
(:class:`~jaxlips.errors.JaxlipsError`, the one error root, and ``OSError``) into a one-line
message and exit status 2, with no traceback. Every subcommand runs with the persistent XLA
compilation cache of :mod:`jaxlips.xla_cache` (``JAXLIPS_XLA_CACHE=off`` turns it off).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from jaxlips import xla_cache
from jaxlips.cli import demo, extract, fit, fit_many, niftysim, simulate
from jaxlips.cli.help_text import tidy
from jaxlips.errors import JaxlipsError

__all__ = ["main", "build_parser", "COMMANDS"]

#: The subcommands, in the order ``jaxlips --help`` lists them.
COMMANDS = (niftysim, extract, simulate, fit, fit_many, demo)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxlips",
        description="Differentiable sticky-lip simulation, video mouth-opening analysis and fitting.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in COMMANDS:
        tidy(module.add_parser(sub))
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
    xla_cache.enable()  # compiled programs kept for the next run (jaxlips.xla_cache), before jax is imported
    try:
        return int(args.func(args) or 0)
    except (JaxlipsError, OSError) as exc:
        print(f"jaxlips {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jaxlips {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
