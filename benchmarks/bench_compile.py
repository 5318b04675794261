"""Where a command's time goes to XLA compiling: each program JAX compiles while a ``jaxlips`` command
runs in this process, with its compile time, summed by program (run by hand).

    .venv/bin/python benchmarks/bench_compile.py [-- jaxlips arguments]

Default: the README's TaL fit (``fit <TaL clip> --box auto --from 0 --duration 0.45 --no-systematic``,
coarse mesh). The persistent cache (``jaxlips.xla_cache``) is off for the run, so every program is
compiled. JAX reports each compilation when ``jax_log_compiles`` is on ("Finished XLA compilation of
jit(f) in … sec"); this script collects those lines instead of printing them.

Measured (2-vCPU VM, session 26): this default, both cores: 68.0 s, of which XLA compiling 14.8 s
(22 %) in 69 programs: ``residuals_and_jacobian`` 2x 7.84 s in all, ``simulated_curves`` 3x 4.67 s,
the solver's step 2x 0.73 s, ``curve_residuals`` 2x 0.66 s. On one XLA thread (as the test suite's
workers and the corpus' run), the README's TaL fit with ``--video`` and the systematic term compiled
34 s of its ~100 s, in 146 programs; above 0.3 s: ``residuals_and_jacobian``
7.9 and 7.1 s (the sticky fit and the non-sticky comparison), ``simulated_curves`` 3.2, 3.0 and 3.3 s
(the onset probe, the fit, the comparison), ``_run`` 2.8 and 2.8 s (the systematic renders and the
video), ``curve_residuals`` 0.6 and 0.6 s, the solver's step 0.8 and 0.7 s. The whole test suite (the
same lines collected in every process by a ``sitecustomize`` hook): 303 s of XLA compiling and 39 s
of lowering to MLIR in a 410 s run on 2 workers (``residuals_and_jacobian`` 17 compiles, 86.7 s;
``simulated_curves`` 29, 57.7 s; ``_run`` 31, 46.5 s); the suite took 420.4 s with an empty
persistent cache and 272.7 s with the same cache filled.
"""

from __future__ import annotations

import logging
import os
import re
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TAL = Path(os.environ.get("JAXLIPS_SHARED", ROOT.parent / "shared")) / "data" / "real" / "tal" / "tal80_70ms_003_cal_lips.mp4"
LINE = re.compile(r"Finished XLA compilation of (.*?) in ([0-9.e-]+) sec")


class Compiles(logging.Handler):
    """Collects (program, seconds) from JAX's compile log lines."""

    def __init__(self):
        super().__init__()
        self.rows: list[tuple[str, float]] = []

    def emit(self, record: logging.LogRecord) -> None:
        m = LINE.search(record.getMessage())
        if m:
            self.rows.append((m.group(1), float(m.group(2))))


def main() -> int:
    args = sys.argv[1:]
    if args[:1] == ["--"]:
        args = args[1:]
    if not args:
        out = Path(os.environ.get("TMPDIR", "/tmp")) / "jaxlips-bench-compile"
        args = ["fit", str(TAL), "--box", "auto", "--from", "0", "--duration", "0.45", "--no-systematic",
                "--out", str(out)]
    os.environ["JAXLIPS_XLA_CACHE"] = "off"
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    os.environ["JAX_LOG_COMPILES"] = "1"
    handler = Compiles()
    logger = logging.getLogger("jax")
    logger.addHandler(handler)
    logger.propagate = False  # the lines are collected, not printed
    from jaxlips.cli import main as jaxlips_main

    t0 = time.perf_counter()
    rc = jaxlips_main(args)
    wall = time.perf_counter() - t0
    total = defaultdict(float)
    count = defaultdict(int)
    for name, sec in handler.rows:
        total[name] += sec
        count[name] += 1
    spent = sum(total.values())
    print(f"jaxlips {' '.join(args)}: {wall:.1f} s, of which XLA compiling {spent:.1f} s "
          f"({spent / wall:.0%}) in {len(handler.rows)} programs")
    for name in sorted(total, key=total.get, reverse=True)[:12]:
        print(f"  {total[name]:7.2f} s  {count[name]:4d}x  {name}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
