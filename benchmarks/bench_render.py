"""Soft opening metrics for one frame: time per frame (jit, vmapped over frames), per JVP tangent,
and XLA memory (``memory_analysis`` of the compiled function).

    .venv/bin/python benchmarks/bench_render.py [--resolution paper] [--frames 16] [--raster-px 160]

profile_metrics (the gap profile, default subdivide 8) and raster_metrics on
``Camera.around_mouth(mesh, raster_px)`` (the soft silhouette; 160 px mouth by default), float64
(float32 broadcast-multiply-reduce patterns are miscompiled by jax 0.10 on this CPU), on a simulated
frame of the ``single`` preset (coarse mesh, frame 10: zipper half open, strands in place) placed on
the chosen mesh's outline by re-simulating at that resolution for a short run.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxlips import Camera, MouthOutline, mouth_mesh, profile_metrics, raster_metrics, scenario_scene, simulate  # noqa: E402


def timeit(f, *a, repeat=5):
    jax.block_until_ready(f(*a))
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*a))
        best = min(best, time.perf_counter() - t0)
    return best


def memory(f, *a):
    m = jax.jit(f).lower(*a).compile().memory_analysis()
    if m is None:
        return float("nan")
    return (m.temp_size_in_bytes + m.output_size_in_bytes + m.argument_size_in_bytes) / 2**20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--resolution", default="coarse")
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--raster-px", type=int, default=160)
    ap.add_argument("--frame", type=int, default=10)
    args = ap.parse_args()

    mesh = mouth_mesh(args.resolution)
    scene, _ = scenario_scene("single", mesh, dtype=jnp.float64)
    tr = simulate(scene, n_frames=args.frame + 1)
    x = tr.positions()[args.frame]
    d = tr.damage[args.frame]
    out = MouthOutline.of(mesh)
    cam = Camera.around_mouth(mesh, args.raster_px)
    F = args.frames
    xs = jnp.broadcast_to(x, (F,) + x.shape)
    ds = jnp.broadcast_to(d, (F,) + d.shape)
    tangent = jnp.asarray(np.random.default_rng(0).normal(scale=1e-3, size=x.shape))
    ts = jnp.broadcast_to(tangent, xs.shape)
    print(f"mesh {args.resolution}: {mesh.num_nodes} nodes, {len(mesh.upper_contour)} contour entries; "
          f"raster {cam.width}x{cam.height} px ({args.raster_px} px mouth); {F} frames vmapped; float64")
    summary = []
    for name, metric in (
        ("profile", lambda xx, dd: profile_metrics(out, xx, dd)),
        (f"raster{args.raster_px}", lambda xx, dd: raster_metrics(out, xx, dd, cam)),
    ):
        def scalars(xx, dd):
            m = metric(xx, dd)
            return jnp.stack([m[k] for k in sorted(m)])

        fwd = jax.jit(jax.vmap(scalars))
        jvp = jax.jit(jax.vmap(lambda xx, dd, tt: jax.jvp(lambda y: scalars(y, dd), (xx,), (tt,))))
        t_f = timeit(fwd, xs, ds) / F
        t_j = timeit(jvp, xs, ds, ts) / F
        m_f = memory(jax.vmap(scalars), xs, ds)
        m_j = memory(jax.vmap(lambda xx, dd, tt: jax.jvp(lambda y: scalars(y, dd), (xx,), (tt,))), xs, ds, ts)
        m1 = memory(scalars, x, d)
        print(f"{name:>10}: forward {t_f * 1e3:8.3f} ms/frame, jvp (value + 1 tangent) {t_j * 1e3:8.3f} ms/frame "
              f"(tangent alone ≈ {(t_j - t_f) * 1e3:.3f} ms); XLA memory {m1:.2f} MiB for 1 frame, "
              f"{m_f:.2f} MiB forward / {m_j:.2f} MiB jvp for {F} frames")
        summary.append(f"{name} fwd {t_f * 1e3:.3f} ms jvp {t_j * 1e3:.3f} ms mem {m1:.2f} MiB")
    print("bench_render: " + "; ".join(summary))


if __name__ == "__main__":
    main()
