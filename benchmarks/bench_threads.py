"""XLA's CPU threads on one simulation: a process pinned to one core against one left to XLA, run by hand.

    .venv/bin/python benchmarks/bench_threads.py [--resolution coarse] [--runs 10] [--duration 1.0]

Runs ``--runs`` simulations of the ``single`` preset (``--duration`` s each, after one to compile) in
fresh processes, one XLA intra-op setting as the test workers and corpus workers have it
(``--xla_cpu_multi_thread_eigen=false``, one OpenMP/BLAS thread):

1. one process left to XLA, then one pinned to a core (``os.sched_setaffinity``), one after the other;
2. two processes side by side, left to XLA, then two side by side, each pinned to a core of its own.

Prints wall and CPU seconds of each, and the ratios pinned / left. Linux only (needs
``os.sched_setaffinity`` and two cores for part 2).

Why (measured, session 20, this 2-vCPU VM): XLA's CPU client sizes its thread pool by the cores the
process may use, and two of its threads take turns running the simulation's loop (``/proc/self/task``:
2.7 and 2.6 s of CPU in 2.9 s of wall, the Python thread 0.02 s). Coarse mesh, 10 runs of 1 s: one
process 2.9 s wall / 5.1 s CPU left to XLA, 2.15 / 2.15 s pinned; two side by side 3.3 and 3.5 s
left, 2.16 and 1.85 s pinned. Paper mesh, 3 runs of 0.2 s: 3.12 s left, 3.47 s pinned (there the second
thread does work). So the test suite pins each worker (``tests/conftest.py``) and the CLI does not pin.

This script, the same day: coarse, 10 runs of 1 s: one process 2.97 s left / 2.42 s pinned (0.81), two
side by side 4.07 and 4.01 s left / 2.57 and 2.13 s pinned apart (0.63); paper, 3 runs of 0.2 s: 2.58 /
2.68 s (1.04), two side by side 4.48 and 4.28 / 3.51 and 3.11 s (0.78).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fitting.corpus import WORKER_ENV  # noqa: E402

CHILD = """
import json, os, sys, time
core = int(sys.argv[1])
if core >= 0:
    os.sched_setaffinity(0, {core})
import jax
from jaxlips.lips.mesh import mouth_mesh
from jaxlips.lips.presets import scenario_scene
from jaxlips.lips.simulate import simulate
scene, _ = scenario_scene("single", mouth_mesh(sys.argv[2]))
duration, runs = float(sys.argv[3]), int(sys.argv[4])
jax.block_until_ready(simulate(scene, duration, 60.0).u)
t, c = time.perf_counter(), time.process_time()
for _ in range(runs):
    jax.block_until_ready(simulate(scene, duration, 60.0).u)
print(json.dumps({"wall": time.perf_counter() - t, "cpu": time.process_time() - c,
                  "threads": len(os.listdir("/proc/self/task"))}))
"""


def _start(core: int, args) -> subprocess.Popen:
    env = {**os.environ, **WORKER_ENV}  # the corpus workers' one-thread settings
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    return subprocess.Popen([sys.executable, "-c", CHILD, str(core), args.resolution, str(args.duration), str(args.runs)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)


def _results(procs) -> list[dict]:
    out = []
    for p in procs:
        text, _ = p.communicate()
        if p.returncode:
            raise SystemExit(f"a child process failed (exit {p.returncode})")
        out.append(json.loads(text.strip().splitlines()[-1]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="coarse", choices=("coarse", "medium", "paper"))
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--duration", type=float, default=1.0)
    args = ap.parse_args(argv)
    if not hasattr(os, "sched_setaffinity"):
        raise SystemExit("needs os.sched_setaffinity (Linux)")
    cores = sorted(os.sched_getaffinity(0))
    print(f"{args.runs} runs of single, {args.duration:g} s, {args.resolution} mesh; cores {cores}")
    (free,) = _results([_start(-1, args)])
    (pinned,) = _results([_start(cores[0], args)])
    print(f"one process   left to XLA: {free['wall']:.2f} s wall, {free['cpu']:.2f} s CPU, {free['threads']} threads")
    print(f"              pinned:      {pinned['wall']:.2f} s wall, {pinned['cpu']:.2f} s CPU, {pinned['threads']} threads"
          f"   (pinned / left: wall {pinned['wall'] / free['wall']:.2f}, CPU {pinned['cpu'] / free['cpu']:.2f})")
    if len(cores) >= 2:
        two_free = _results([_start(-1, args), _start(-1, args)])
        two_pinned = _results([_start(cores[0], args), _start(cores[1], args)])
        wf, wp = max(r["wall"] for r in two_free), max(r["wall"] for r in two_pinned)
        print("two processes left to XLA: " + ", ".join(f"{r['wall']:.2f} s" for r in two_free) + " wall")
        print("              pinned apart: " + ", ".join(f"{r['wall']:.2f} s" for r in two_pinned)
              + f" wall   (pinned / left, the slower of each pair: {wp / wf:.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
