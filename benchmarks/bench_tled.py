"""TLED solver throughput and forward-mode cost (run by hand, not in CI).

    .venv/bin/python benchmarks/bench_tled.py [--steps 200] [--repeats 3]

Reports element-steps per second for NiftySim's timing model (40×40×16 = 25,600 H8) and for the
paper-resolution mouth mesh (~3,400 H8, tissue + saliva materials), in float32 and float64; the
wall-time ratio of a 2-tangent forward-mode JVP (vmap over tangents) to the forward run; and XLA's
temporary-memory estimate of both at two step counts, to show that memory does not grow with the
number of steps. The last line is a one-line summary.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time

import jaxlips  # noqa: F401  (sets the XLA CPU flag before JAX starts)
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from jaxlips import BoundaryConditions, make_model, mouth_mesh, read_niftysim, simulate_model  # noqa: E402
from jaxlips.lips.mesh import SALIVA  # noqa: E402
from jaxlips.shared_data import shared_path  # noqa: E402


def timing_model(dtype):
    path = shared_path("reference", "niftysim", "models", "timing_40x40x16.xml")
    if not path.exists():
        sys.exit(f"missing {path}: set $JAXLIPS_SHARED")
    return read_niftysim(path).to_tled(dtype=dtype)


def mouth_model(dtype):
    mesh = mouth_mesh("paper")
    n = mesh.num_nodes
    saliva = mesh.region == SALIVA
    prescribed = np.zeros((3, n), bool)
    prescribed[:, mesh.fixed_nodes] = True
    force = np.zeros((1, 3, n))
    upper = mesh.nodes[:, 1] > 0
    force[0, 1, upper] = 1e-5
    force[0, 1, ~upper] = -1e-5
    bcs = BoundaryConditions(prescribed=prescribed, disp=np.zeros((0, 3, n)), force=force, gravity=np.zeros((0, 3)),
                             gravity_mask=np.zeros((0, n)), disp_shapes=(), force_shapes=(1,), gravity_shapes=())
    return make_model(mesh.nodes, mesh.elements, mu=np.where(saliva, 7700.0, 800.0),
                      bulk=np.where(saliva, 191000.0, 7000.0), density=1050.0, dt=1e-5, total_time=0.3,
                      damping=80.0, bcs=bcs, dtype=dtype)


def best_time(fn, repeats):
    jax.block_until_ready(fn())  # compile
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t)
    return best


def forward_and_jvp(model, steps):
    weights = jnp.ones((model.num_nodes, 3), model.dtype)

    def scalar(scales):
        m = eqx.tree_at(lambda m: (m.mu, m.damping), model, (model.mu * scales[0], model.damping * scales[1]))
        return jnp.sum(weights * simulate_model(m, steps, check_finite=False).u_final)

    ones = jnp.ones(2, model.dtype)
    fwd = jax.jit(scalar)
    # the two tangents one after the other (lax.map): batching them with vmap was 13x slower than
    # one forward run on this CPU (XLA's batched gathers/scatters), sequential is 2 x ~1.8x
    jvp2 = jax.jit(lambda s: jax.lax.map(lambda t: jax.jvp(scalar, (s,), (t,))[1], jnp.eye(2, dtype=model.dtype)))
    return fwd, jvp2, ones


def temp_bytes(jitted, *args):
    return jitted.lower(*args).compile().memory_analysis().temp_size_in_bytes


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"jax {jax.__version__}, devices {jax.devices()}, XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}")
    rates = {}
    for name, build in (("timing_40x40x16", timing_model), ("mouth_paper", mouth_model)):
        for dtype in (np.float32, np.float64):
            model = build(dtype)
            t = best_time(lambda: simulate_model(model, args.steps, check_finite=False).u_final, args.repeats)
            rate = args.steps * model.num_elements / t
            rates[(name, np.dtype(dtype).name)] = rate
            print(f"{name:16s} {np.dtype(dtype).name}: {model.num_elements} el, {args.steps} steps in {t:.3f} s "
                  f"-> {rate:.3g} element-steps/s", flush=True)
    # forward-mode cost and memory on the mouth mesh, float32
    model = mouth_model(np.float32)
    fwd, jvp2, ones = forward_and_jvp(model, args.steps)
    t_fwd = best_time(lambda: fwd(ones), args.repeats)
    t_jvp = best_time(lambda: jvp2(ones), args.repeats)
    ratio = t_jvp / t_fwd
    print(f"2-tangent JVP / forward ({args.steps} steps, mouth f32): {t_jvp:.3f} s / {t_fwd:.3f} s = {ratio:.2f}x")
    mem = {}
    for steps in (args.steps, 10 * args.steps):
        f, j, o = forward_and_jvp(model, steps)
        mem[steps] = (temp_bytes(f, o), temp_bytes(j, o))
        print(f"XLA temp memory at {steps} steps: forward {mem[steps][0] / 2**20:.2f} MiB, "
              f"JVP {mem[steps][1] / 2**20:.2f} MiB")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS of this process: {rss:.0f} MiB")
    s = args.steps
    print(
        "SUMMARY: "
        f"timing f32 {rates[('timing_40x40x16', 'float32')]:.3g}, f64 {rates[('timing_40x40x16', 'float64')]:.3g}; "
        f"mouth f32 {rates[('mouth_paper', 'float32')]:.3g}, f64 {rates[('mouth_paper', 'float64')]:.3g} element-steps/s; "
        f"JVP2/fwd {ratio:.2f}x; JVP temp memory {mem[s][1] / 2**20:.2f} MiB @ {s} steps vs "
        f"{mem[10 * s][1] / 2**20:.2f} MiB @ {10 * s} steps; device {jax.devices()[0].platform}"
    )


if __name__ == "__main__":
    main()
