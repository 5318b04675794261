"""Do the fit's error bars cover the truth as often as they claim? A study on synthetic clips.

Each clip: a mouth simulated with known glue strength g and evaporation rate φ (a Halton sequence
over log g ∈ [0.04, 0.16] × log φ ∈ [40, 200] /s, inside the range the start search covers), rendered,
measured with OpenCV and fitted from a start 2× off in g and φ, the muscle gain from its default
(the built-in demo's chain,
:func:`fitting.orchestrate.fit_clip` with ``truth``). Each clip's final Jacobian and residuals are
kept, with the shifts of the measurement's systematic term (:mod:`fitting.systematic`: three renders
of the fitted mouth), so every covariance method of :mod:`fitting.covariance` is scored on the same
fits, with and without that term: the coverage is the share of clips whose truth lies within ±2 SE
(in log space, where the fit works).

    python benchmarks/coverage_study.py --out /tmp/coverage --clips 40 --part 0/2   # one core
    python benchmarks/coverage_study.py --out /tmp/coverage --clips 40 --part 1/2   # the other
    python benchmarks/coverage_study.py --out /tmp/coverage --summarize             # table + figure

A clip already in ``--out`` is not fitted again; ``--add-shifts`` (with ``--part``) adds the
systematic shifts to clips fitted without them.

Measured at 9ec1148 (2-core CPU, float32, coarse mouth; clips 0–19 fitted first, 20–39 afterwards):

    share within ±2 SE     glue strength   evaporation rate
    hac                    75 %            62 %
    ar1                    62 %            55 %
    gauss-newton           50 %            45 %
    hac+render (default)   90 %            85 %     (clips 0-19: 95 % / 90 %; 20-39: 85 % / 80 %)
    ar1+render             88 %            82 %
    gauss-newton+render    88 %            80 %

|relative error| median 0.9 % (glue) and 0.6 % (evaporation); 40/40 converged; 49 s per clip
(median). Four fits ended in another basin of the loss (clips 13, 28, 34: 12–28 % off in glue;
clip 25: 11 %), the start search and its three LM runs having missed the truth's; they are most of
the misses left.

Measured again at 3c31397 (session 25: after the lips method's corner taper and teeth bridges of
b0d089d, which change every clip's curves; one core, one XLA thread), clips 0–39 and then 20 more,
40–59, fitted afterwards as a held-out check (``--clips 60``):

    share within ±2 SE     clips 0-39   clips 40-59   all 60
    hac                    70 / 65 %                  77 / 70 %
    ar1                    62 / 55 %                  72 / 60 %
    gauss-newton           45 / 45 %                  53 / 48 %
    hac+render (default)   92 / 82 %    95 / 90 %     93 / 85 %   (glue strength / evaporation rate)
    ar1+render             92 / 80 %                  93 / 83 %
    gauss-newton+render    90 / 78 %                  92 / 82 %

|relative error| median 0.8 % (glue) and 0.5 % (evaporation); 60/60 converged; 37 s per clip
(median). Five fits ended in another basin (clips 13, 28, 34, 40, 44: 8–54 % off in one or both,
|z| 4.6–13.8), the rest of the misses are evaporation rates 2.0–3.1 SE off (clips 25, 32, 35, 39).
Not adopted: a Student-t factor on the error bars for the three renders' degrees of freedom
(Welch–Satterthwaite with the residuals' part): 82 → 85 % on clips 0–39 (clip 39 only), nothing on
the held-out 40–59, and 10–60 % wider bars on the clips already covered.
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
    shifts = np.asarray(r.extra.get("systematic_shifts", np.zeros((0, len(r.names)))), np.float64)
    np.savez(path, jacobian=r.jacobian, residuals=r.residuals, shifts=shifts, row=json.dumps(row))
    print(f"clip {i}: " + ", ".join(f"{n} {r.values[n]:.4g} ± {r.stderr[n]:.2g} (true {truth[n]:.4g})"
                                    for n in SAL) + f"  [{row['wall_s']:.0f} s]", flush=True)


def add_shifts(out: Path, resolution: str, part: tuple[int, int] = (0, 1)) -> None:
    """The measurement's systematic shifts (:mod:`fitting.systematic`) of clips fitted without them
    (a study run before they existed), from their fitted values; written into their files."""
    from fitting.problem import fit_scene, make_problem
    from fitting.synthetic import synthetic_video
    from fitting.systematic import systematic_shifts
    from jaxlips.lips.mesh import mouth_mesh

    mesh = mouth_mesh(resolution)
    for p in sorted(out.glob("clip_*.npz")):
        z = dict(np.load(p))
        row = json.loads(str(z["row"]))
        if z.get("shifts") is not None and z["shifts"].size or row["clip"] % part[1] != part[0]:
            continue
        renders = {}

        def measure(values, phase, origin=0.0):
            if phase not in renders:
                renders[phase] = synthetic_video(resolution=mesh, truth=values, phase=phase, start=origin).target
            return renders[phase]

        problem = make_problem(fit_scene("single", mesh, fps=60.0), measure(row["values"], 0.0), row["names"])
        z["shifts"] = systematic_shifts(problem, row["values"], measure)
        np.savez(p, **z)
        print(f"clip {row['clip']}: shifts {np.round(100 * z['shifts'][:, :2], 2).tolist()} %", flush=True)


def summarize(out: Path) -> dict:
    from fitting.covariance import METHODS, covariance

    rows = []
    for p in sorted(out.glob("clip_*.npz")):
        z = np.load(p)
        row = json.loads(str(z["row"]))
        row["jac"], row["res"] = z["jacobian"], z["residuals"]
        row["shifts"] = z["shifts"] if "shifts" in z and z["shifts"].size else None
        rows.append(row)
    if not rows:
        raise SystemExit(f"no clips in {out}")
    from fitting.systematic import systematic_covariance

    methods = {m: (m, False) for m in METHODS}
    if all(r["shifts"] is not None for r in rows):
        methods.update({f"{m}+render": (m, True) for m in METHODS})
    table = {}
    zs = {}
    for label, (method, render) in methods.items():
        hits = {n: [] for n in SAL}
        zs[label] = {n: [] for n in SAL}
        for row in rows:
            cov = covariance(row["jac"], row["res"], blocks=3, method=method)
            if render:
                cov = cov + systematic_covariance(row["shifts"])
            for n in SAL:
                k = row["names"].index(n)
                se = float(np.sqrt(cov[k, k])) if np.isfinite(cov[k, k]) else np.inf
                z = (np.log(row["values"][n]) - np.log(row["truth"][n])) / se
                zs[label][n].append(z)
                hits[n].append(abs(z) <= 2.0)
        table[label] = {n: float(np.mean(h)) for n, h in hits.items()}
    n = len(rows)
    best = "hac+render" if "hac+render" in zs else "hac"
    print(f"clip  true g   fitted g  z(hac) z({best})   true φ   fitted φ  z(hac) z({best})  converged")
    for j, row in enumerate(rows):
        print(f"{row['clip']:4d}  {row['truth'][SAL[0]]:.4f}  {row['values'][SAL[0]]:.4f}  {zs['hac'][SAL[0]][j]:+6.2f} "
              f"{zs[best][SAL[0]][j]:+6.2f}  {row['truth'][SAL[1]]:7.2f}  {row['values'][SAL[1]]:8.2f}  "
              f"{zs['hac'][SAL[1]][j]:+6.2f} {zs[best][SAL[1]][j]:+6.2f}  {row['converged']}")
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
        shown = (("hac", "s"), ("gauss-newton", "x")) + ((("hac+render", "o"),) if "hac+render" in zs else (("ar1", "o"),))
        for j, (label, mark) in enumerate(shown):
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
    ap.add_argument("--add-shifts", action="store_true",
                    help="compute the measurement's systematic shifts of clips fitted without them (with --part)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    if a.summarize:
        summarize(a.out)
        return 0
    k, n = (int(x) for x in a.part.split("/"))
    if a.add_shifts:
        add_shifts(a.out, a.resolution, (k, n))
        return 0
    for i in range(a.clips):
        if i % n == k:
            run_clip(i, a.out, a.resolution, tuple(a.fit.split(",")) if a.fit else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
