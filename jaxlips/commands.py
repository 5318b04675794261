"""Registration of every ``jaxlips`` subcommand (each defined next to the code it runs)."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import re

__all__ = ["register_all", "plain_text", "BOX_METAVAR"]

#: how every subcommand that takes a mouth box writes its argument
BOX_METAVAR = "auto|x,y,w,h"

_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?([^`<]*?)(?:\s*<[^`>]*>)?`")

# (module, function) pairs; each function adds one subcommand to the subparsers object.
_COMMANDS = (
    ("jaxlips.io.niftysim_command", "add_parser"),  # jaxlips niftysim
    ("analysis.cli", "add_parser"),  # jaxlips extract
    ("jaxlips.scenarios", "add_parser"),  # jaxlips simulate
    ("fitting.cli", "add_parser"),  # jaxlips fit
    ("jaxlips.demo", "add_parser"),  # jaxlips demo
)


def plain_text(text: str | None) -> str | None:
    """``text`` with reStructuredText markup (double and single back-quotes, roles such as
    :func:`~a.b`, which becomes b) turned into plain text for ``--help``."""
    if not text:
        return text
    text = _ROLE.sub(lambda m: m.group(1).rsplit(".", 1)[-1] if "~" in m.group(0) else m.group(1), text)
    text = re.sub(r"``(.+?)``", r"\1", text, flags=re.S)
    return re.sub(r"(?<![\w`])`([^`\n]+)`(?![\w`])", r"\1", text)


def _tidy(parser: argparse.ArgumentParser) -> None:
    """Plain-text help and one box syntax for a subcommand's parser, whoever wrote it."""
    parser.description = plain_text(parser.description)
    parser.epilog = plain_text(parser.epilog)
    for action in parser._actions:
        if action.help and action.help is not argparse.SUPPRESS:
            action.help = plain_text(action.help)
        if "--box" in action.option_strings:
            action.metavar = BOX_METAVAR


def register_all(sub: argparse._SubParsersAction) -> None:
    for module, func in _COMMANDS:
        try:
            found = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:  # its package is not written yet
            found = False
        if not found:
            continue
        parser = getattr(importlib.import_module(module), func)(sub)
        if isinstance(parser, argparse.ArgumentParser):
            _tidy(parser)
