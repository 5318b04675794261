"""Help text shared by the subcommands: plain text for ``--help`` and one box syntax everywhere."""

from __future__ import annotations

import argparse
import re

__all__ = ["plain_text", "tidy", "BOX_METAVAR"]

#: how every subcommand that takes a mouth box writes its argument
BOX_METAVAR = "auto|x,y,w,h"

_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?([^`<]*?)(?:\s*<[^`>]*>)?`")

def plain_text(text: str | None) -> str | None:
    """``text`` with reStructuredText markup (double and single back-quotes, roles such as
    :func:`~a.b`, which becomes b) turned into plain text for ``--help``."""
    if not text:
        return text
    text = _ROLE.sub(lambda m: m.group(1).rsplit(".", 1)[-1] if "~" in m.group(0) else m.group(1), text)
    text = re.sub(r"``(.+?)``", r"\1", text, flags=re.S)
    return re.sub(r"(?<![\w`])`([^`\n]+)`(?![\w`])", r"\1", text)


def tidy(parser: argparse.ArgumentParser) -> None:
    """Plain-text help and one box syntax for a subcommand's parser, whoever wrote it."""
    parser.description = plain_text(parser.description)
    parser.epilog = plain_text(parser.epilog)
    for action in parser._actions:
        if action.help and action.help is not argparse.SUPPRESS:
            action.help = plain_text(action.help)
        if "--box" in action.option_strings:
            action.metavar = BOX_METAVAR
