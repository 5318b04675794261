"""The command line's persistent XLA compilation cache (``jaxlips.xla_cache``): a command run with the
cache off, then with an empty cache, then again with the cache the second run filled, side by side in
one run of this script (the same machine and hour), as wall-time ratios to the first.

Run by hand from a set-up checkout: ``.venv/bin/python benchmarks/bench_xla_cache.py [--repeat 2]
[-- jaxlips arguments]`` (default ``demo``: the README's main job).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run(args: list[str], env: dict[str, str], out: Path) -> float:
    cmd = [sys.executable, "-m", "jaxlips.cli", *args, "--out", str(out)]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
    return wall


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=1, help="rounds of (off, empty, filled)")
    ap.add_argument("command", nargs="*", default=["demo"])
    a = ap.parse_args()
    base = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "JAXLIPS_XLA_CACHE")}
    tmp = Path(tempfile.mkdtemp(prefix="jaxlips-bench-cache-"))
    try:
        for r in range(a.repeat):
            cache = tmp / f"cache{r}"
            off = run(a.command, {**base, "JAXLIPS_XLA_CACHE": "off"}, tmp / f"off{r}")
            empty = run(a.command, {**base, "JAXLIPS_XLA_CACHE": str(cache)}, tmp / f"empty{r}")
            filled = run(a.command, {**base, "JAXLIPS_XLA_CACHE": str(cache)}, tmp / f"filled{r}")
            size = sum(p.stat().st_size for p in cache.iterdir()) / 1e6
            print(f"jaxlips {' '.join(a.command)}: cache off {off:.1f} s; empty cache {empty:.1f} s "
                  f"({empty / off:.2f}x); filled {filled:.1f} s ({filled / off:.2f}x); cache {size:.0f} MB",
                  flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
