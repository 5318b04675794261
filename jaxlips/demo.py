"""``jaxlips demo``: the built-in default job (the README's main command).

For now: run NiftySim's own example model (``cubehex10``) from the shared reference data with the
TLED solver and print how far the result is from NiftySim's.
"""

from __future__ import annotations

import argparse

from .errors import JaxlipsError
from .shared_data import shared_path

__all__ = ["add_parser", "run_demo"]

_MODELS = ("cubehex10", "block_compress", "single_hex_uniaxial", "single_hex_guide")


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("demo", help="run the built-in default job", description=__doc__)
    p.add_argument("--model", choices=_MODELS, default="cubehex10", help="which NiftySim reference model to run")
    p.set_defaults(func=run_demo)
    return p


def run_demo(args: argparse.Namespace) -> int:
    from .io.niftysim_command import run_niftysim

    ref = shared_path("reference", "niftysim")
    model = ref / "models" / f"{args.model}.xml"
    u_ref = ref / "outputs" / f"{args.model}_U_final.txt"
    if not model.exists() or not u_ref.exists():
        raise JaxlipsError(f"the NiftySim reference data is not at {ref} (set $JAXLIPS_SHARED)")
    ns = argparse.Namespace(model=model, out=None, dtype="float64", compare=u_ref, assembly="scatter")
    return run_niftysim(ns)
