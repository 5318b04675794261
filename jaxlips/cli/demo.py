"""``jaxlips demo``: the built-in default job (the README's main command).

Runs the fit demo (``jaxlips fit`` with no input): simulate a sticky mouth with known glue strength
and evaporation rate on the coarse mesh, hard-render it to frames, extract its opening curves with
the OpenCV pipeline, fit the parameters from a start 2x off in glue strength and evaporation rate (the muscle gain from its default) and print recovered vs true values; the
results go to ``--out`` (default ``jaxlips-demo/``: params.json, curves.csv, fit.png).

``--niftysim MODEL`` instead runs one of NiftySim's reference models from the shared data with the
TLED solver and prints how far the result is from NiftySim's.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxlips.errors import JaxlipsError
from jaxlips.shared_data import shared_path

__all__ = ["add_parser", "run_demo"]

_MODELS = ("cubehex10", "block_compress", "single_hex_uniaxial", "single_hex_guide")


_DESCRIPTION = """\
Run the built-in default job, the fit demo ('jaxlips fit' with no input): simulate a sticky mouth
with known glue strength and evaporation rate on the coarse mesh, render it to frames, extract its
opening curves with the OpenCV pipeline, fit the parameters and print recovered against true
values. The results go to --out: params.json, curves.csv and fit.png.

--niftysim MODEL instead runs one of NiftySim's reference models from the shared data with the TLED
solver and prints how far its result is from NiftySim's.
"""


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("demo", help="run the built-in default job (the fit demo)", description=_DESCRIPTION,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("jaxlips-demo"), metavar="DIR",
                   help="output folder of the fit demo, created if missing (default jaxlips-demo)")
    p.add_argument("--niftysim", choices=_MODELS, default=None, metavar="MODEL",
                   help=f"run a NiftySim reference model instead: {', '.join(_MODELS)} (default: the fit demo)")
    p.set_defaults(func=run_demo)
    return p


def run_demo(args: argparse.Namespace) -> int:
    if args.niftysim is None:
        from jaxlips.cli.fit import add_parser as add_fit

        parser = argparse.ArgumentParser(prog="jaxlips")
        add_fit(parser.add_subparsers(dest="command"))
        fit_args = parser.parse_args(["fit", "--out", str(args.out)])
        return fit_args.func(fit_args)
    from jaxlips.cli.niftysim import run_niftysim

    ref = shared_path("reference", "niftysim")
    model = ref / "models" / f"{args.niftysim}.xml"
    u_ref = ref / "outputs" / f"{args.niftysim}_U_final.txt"
    if not model.exists() or not u_ref.exists():
        raise JaxlipsError(f"the NiftySim reference data is not at {ref} (set $JAXLIPS_SHARED)")
    ns = argparse.Namespace(model=model, out=None, dtype="float64", compare=u_ref, assembly="scatter")
    return run_niftysim(ns)
