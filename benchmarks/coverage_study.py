"""Do the fit's error bars cover the truth as often as they claim? A study on synthetic clips.

Each clip: a mouth simulated with known glue strength g and evaporation rate φ (a Halton sequence
over log g ∈ [0.04, 0.16] × log φ ∈ [40, 200] /s, inside the range the start search covers), rendered,
measured with OpenCV and fitted from a start 2× off in g and φ, the muscle gain from its default
(the built-in demo's chain,
:func:`fitting.orchestrate.fit_clip` with ``truth``). Each clip's final Jacobian and residuals are
kept, so every covariance method of :mod:`fitting.covariance` is scored on the same fits: the
coverage is the share of clips whose truth lies within ±2 SE (in log space, where the fit works).

    python benchmarks/coverage_study.py --out /tmp/coverage --clips 20 --part 0/2   # one core
    python benchmarks/coverage_study.py --out /tmp/coverage --clips 20 --part 1/2   # the other
    python benchmarks/coverage_study.py --out /tmp/coverage --summarize             # table + figure

A clip already in ``--out`` is not fitted again.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

G_RANGE = (0.04, 0.16)
PHI_RANGE = (40.0, 200.0)
SAL = ("glue_strength", "evaporation_rate")


def halton(i: int, base: int) -> float:
    f, r = 1.0, 0.0
    while i > 0:
        f /= base
        r += f * (i % base)
        i //= base
    return r


def truth_of(i: int) -> dict[str, float]:
    """Clip i's true values (Halton points 1, 2, ... in the log box)."""
    u, v = halton(i + 1, 2), halton(i + 1, 3)
    g = float(np.exp(np.log(G_RANGE[0]) + u * np.log(G_RANGE[1] / G_RANGE[0])))
    phi = float(np.exp(np.log(PHI_RANGE[0]) + v * np.log(PHI_RANGE[1] / PHI_RANGE[0])))
    return {"glue_strength": round(g, 5), "evaporation_rate": round(phi, 3)}


def run_clip(i: int, out: Path, resolution: str, names: tuple[str, ...] | None = None) -> None:
    from fitting.orchestrate import fit_clip

    path = out / f"clip_{i:03d}.npz"
    if path.exists():
        return
    truth = truth_of(i)
    t0 = time.perf_counter()
    r = fit_clip(None, None, resolution=resolution, truth=truth, nonsticky=False, progress=False, names=names)
    row = {"clip": i, "truth": truth, "values": r.values, "stderr": r.stderr, "converged": r.converged,
           "iterations": r.iterations, "simulations": r.n_simulations, "wall_s": time.perf_counter() - t0,
           "names": list(r.names), "loss": r.loss, "lm_starts": r.extra.get("lm_starts", []),
           "dof": int(r.residuals.size - len(r.names))}
    np.savez(path, jacobian=r.jacobian, residuals=r.residuals, row=json.dumps(row))
    print(f"clip {i}: " + ", ".join(f"{n} {r.values[n]:.4g} ± {r.stderr[n]:.2g} (true {truth[n]:.4g})"
                                    for n in SAL) + f"  [{row['wall_s']:.0f} s]", flush=True)


def summarize(out: Path) -> dict:
    from fitting.covariance import METHODS, covariance

    rows = []
    for p in sorted(out.glob("clip_*.npz")):
        z = np.load(p)
        row = json.loads(str(z["row"]))
        row["jac"], row["res"] = z["jacobian"], z["residuals"]
        rows.append(row)
    if not rows:
        raise SystemExit(f"no clips in {out}")
    methods = {m: dict(method=m) for m in METHODS}
    table = {}
    zs = {}
    for label, kw in methods.items():
        hits = {n: [] for n in SAL}
        zs[label] = {n: [] for n in SAL}
        for row in rows:
            cov = covariance(row["jac"], row["res"], blocks=3, **kw)
            for n in SAL:
                k = row["names"].index(n)
                se = float(np.sqrt(cov[k, k])) if np.isfinite(cov[k, k]) else np.inf
                z = (np.log(row["values"][n]) - np.log(row["truth"][n])) / se
                zs[label][n].append(z)
                hits[n].append(abs(z) <= 2.0)
        table[label] = {n: float(np.mean(h)) for n, h in hits.items()}
    n = len(rows)
    print("clip  true g   fitted g  z(ar1)   true φ   fitted φ  z(ar1)  converged")
    for j, row in enumerate(rows):
        print(f"{row['clip']:4d}  {row['truth'][SAL[0]]:.4f}  {row['values'][SAL[0]]:.4f}  {zs['ar1'][SAL[0]][j]:+6.2f}  "
              f"{row['truth'][SAL[1]]:7.2f}  {row['values'][SAL[1]]:8.2f}  {zs['ar1'][SAL[1]][j]:+6.2f}  {row['converged']}")
    print(f"{n} clips; share with the truth within ±2 SE (log space):")
    for label, cov in table.items():
        print(f"  {label:14s} " + "  ".join(f"{k} {100 * v:.0f} %" for k, v in cov.items()))
    rel = {k: [abs(r["values"][k] / r["truth"][k] - 1) for r in rows] for k in SAL}
    print("  |relative error| median / max: " + "  ".join(
        f"{k} {100 * np.median(v):.1f} % / {100 * np.max(v):.1f} %" for k, v in rel.items()))
    print(f"  converged: {sum(r['converged'] for r in rows)}/{n}; wall per clip median "
          f"{np.median([r['wall_s'] for r in rows]):.0f} s")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, name in zip(axes, SAL):
        for j, (label, mark) in enumerate((("ar1", "o"), ("hac", "s"), ("gauss-newton", "x"))):
            z = np.clip(zs[label][name], -30, 30)
            ax.plot(np.arange(n) + 0.15 * j, z, mark, label=f"{label}: {100 * table[label][name]:.0f} % within ±2")
        ax.axhspan(-2, 2, color="0.9")
        ax.set_title(name)
        ax.set_xlabel("clip")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("(log fitted − log true) / SE (clipped at ±30)")
    fig.suptitle(f"coverage of ±2 SE on {n} synthetic clips (render → OpenCV → fit)")
    fig.tight_layout()
    fig.savefig(out / "coverage.png", dpi=110)
    print(f"wrote {out / 'coverage.png'}")
    return table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--clips", type=int, default=20)
    ap.add_argument("--part", default="0/1", help="K/N: fit the clips i with i %% N == K")
    ap.add_argument("--resolution", default="coarse")
    ap.add_argument("--fit", default=None, help="comma-separated fitted parameters (default the demo's: "
                    "glue_strength,evaporation_rate,muscle_gain)")
    ap.add_argument("--summarize", action="store_true")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    if a.summarize:
        summarize(a.out)
        return 0
    k, n = (int(x) for x in a.part.split("/"))
    for i in range(a.clips):
        if i % n == k:
            run_clip(i, a.out, a.resolution, tuple(a.fit.split(",")) if a.fit else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
