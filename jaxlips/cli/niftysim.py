"""``jaxlips niftysim``: run a NiftySim model file as NiftySim would and write the final displacements."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["add_parser", "run_niftysim", "compare_displacements", "agreement_line", "AGREEMENT"]

#: largest |u - u_ref|, as a fraction of the largest reference displacement, that counts as agreeing
#: with the reference (NiftySim runs in float32: our float64 results on its example models differ by
#: ~1e-5 of the largest displacement; a wrong load, boundary condition or material is percents off)
AGREEMENT = 1e-3


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "niftysim",
        help="run a NiftySim XML model (H8, neo-Hookean) and write the final displacements",
        description=(
            "Run a NiftySim XML model with the TLED solver, with NiftySim's time conventions "
            "(N = int(T/dt + 0.5), N + 1 updates), and write the final displacements as "
            "'node ux uy uz' rows (0-based node ids, full precision)."
        ),
    )
    p.add_argument("model", type=Path, help="NiftySim model file (.xml)")
    p.add_argument("--out", type=Path, default=None, help="output file for the final displacements; its folder is created if missing (default: none)")
    p.add_argument(
        "--dtype", choices=("float32", "float64"), default="float64",
        help="floating-point precision (NiftySim itself runs float32; default float64)",
    )
    p.add_argument(
        "--compare", type=Path, default=None, metavar="U_REF.txt",
        help="a reference 'node ux uy uz' file (e.g. NiftySim's output): print the largest difference and "
        f"whether it agrees (within {AGREEMENT * 100:g} %% of the largest reference displacement; default: none)",
    )
    p.add_argument("--assembly", choices=("scatter", "gather"), default="scatter", help="force assembly method (default scatter)")
    p.set_defaults(func=run_niftysim)
    return p


def _reference(u: np.ndarray, ref_path: Path) -> np.ndarray:
    from jaxlips.errors import ModelFileError

    try:
        ref = np.loadtxt(ref_path, comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise ModelFileError(f"cannot read reference displacements {ref_path}: {exc}") from None
    if ref.shape != (len(u), 4):
        raise ModelFileError(f"{ref_path}: expected {len(u)} rows of 'node ux uy uz', found shape {ref.shape}")
    order = np.argsort(ref[:, 0])
    return ref[order, 1:]


def compare_displacements(u: np.ndarray, ref_path: Path) -> float:
    """max |u − u_ref| / max |u_ref| against a ``node ux uy uz`` file."""
    ref_u = _reference(u, ref_path)
    scale = np.abs(ref_u).max()
    return float(np.abs(u - ref_u).max() / (scale if scale > 0 else 1.0))


def agreement_line(u: np.ndarray, ref_path: Path, tolerance: float = AGREEMENT) -> tuple[str, bool]:
    """The line ``--compare`` prints, with its verdict, and whether the two agree: the largest
    difference, in the model's length unit (NiftySim files carry none; SI models: m) and as a
    fraction of the largest reference displacement, against ``tolerance`` (that fraction)."""
    ref_u = _reference(u, ref_path)
    scale = float(np.abs(ref_u).max())
    diff = float(np.abs(u - ref_u).max())
    rel = diff / (scale if scale > 0 else 1.0)
    ok = bool(rel <= tolerance)
    verdict = "agrees" if ok else "DIFFERS"
    line = (f"max |u - u_ref| = {diff:.2e} (model length unit) = {rel * 100:.3g} % of the largest reference "
            f"displacement {scale:.3g}: {verdict} (agreement: within {tolerance * 100:g} %)")
    return line, ok


def run_niftysim(args: argparse.Namespace) -> int:
    import jax

    from jaxlips.io.atomic import check_writable

    if args.out is not None:  # before the run
        check_writable(args.out)

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    from jaxlips.fem.dynamics import simulate_model as simulate
    from jaxlips.io.niftysim import read_niftysim, write_displacements

    model_file = read_niftysim(args.model)
    model = model_file.to_tled(dtype=np.dtype(args.dtype), assembly=args.assembly)
    n = model_file.num_updates
    print(
        f"{args.model.name}: {len(model_file.nodes)} nodes, {len(model_file.elements)} H8 elements, "
        f"dt = {model_file.dt:g} s, {n} updates ({args.dtype})",
        file=sys.stderr,
    )
    t0 = time.perf_counter()
    traj = simulate(model, n)
    u = np.asarray(traj.u_final)
    wall = time.perf_counter() - t0
    rate = n * len(model_file.elements) / wall
    print(f"done in {wall:.2f} s (compile included): {rate:.3g} element-steps/s", file=sys.stderr)
    if args.out is not None:
        write_displacements(
            args.out, u, header=f"node ux uy uz  (0-based node ids; state after {n} updates, time={n * model_file.dt:g})"
        )
        print(f"wrote {args.out}", file=sys.stderr)
    if args.compare is not None:
        line, _ = agreement_line(u, args.compare)
        print(line)
    return 0
