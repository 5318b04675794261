"""Registration of every ``jaxlips`` subcommand (each defined next to the code it runs)."""

from __future__ import annotations

import argparse

__all__ = ["register_all"]


def register_all(sub: argparse._SubParsersAction) -> None:
    from .io.niftysim_command import add_parser as add_niftysim

    add_niftysim(sub)
    try:
        from analysis.cli import add_parser as add_extract
    except ImportError:  # the analysis command is being built alongside
        add_extract = None
    if add_extract is not None:
        add_extract(sub)
    from .demo import add_parser as add_demo

    add_demo(sub)
