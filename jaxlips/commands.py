"""Registration of every ``jaxlips`` subcommand (each defined next to the code it runs)."""

from __future__ import annotations

import argparse
import importlib
import importlib.util

__all__ = ["register_all"]

# (module, function) pairs; each function adds one subcommand to the subparsers object.
_COMMANDS = (
    ("jaxlips.io.niftysim_command", "add_parser"),  # jaxlips niftysim
    ("analysis.cli", "add_parser"),  # jaxlips extract
    ("jaxlips.scenarios", "add_parser"),  # jaxlips simulate
    ("fitting.cli", "add_parser"),  # jaxlips fit
    ("jaxlips.demo", "add_parser"),  # jaxlips demo
)


def register_all(sub: argparse._SubParsersAction) -> None:
    for module, func in _COMMANDS:
        try:
            found = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:  # its package is not written yet
            found = False
        if not found:
            continue
        getattr(importlib.import_module(module), func)(sub)
