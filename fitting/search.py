"""The start search: the best point of nested log grids of the saliva parameters before LM."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxlips.lips.parameters import PARAMETER_INFO

from .errors import FitError
from .problem import FitProblem, residuals, unknowns, values_of

__all__ = ["search_start", "search_candidates", "realigned_candidates", "batched_by_default", "SEARCH_LEVELS", "SEARCHED", "DISTINCT"]

#: Factors tried for each searched parameter before Levenberg–Marquardt: a coarse log grid around the
#: start (0.45x to 2.2x, steps of ~1.5x), then a finer one around the coarse grid's best point (steps of
#: ~1.22x; see :func:`search_start`). No product of the factors is within 9 % of 0.5 or 2, so from a
#: start 2x off the search does not land on the answer by construction: LM does the last ~10 %.
SEARCH_LEVELS = ((0.45, 0.67, 1.0, 1.5, 2.2), (0.82, 1.0, 1.22))
#: The parameters the start search varies (the physical ones; nuisances stay at their start).
SEARCHED = ("glue_strength", "evaporation_rate")
#: Two candidates of :func:`search_candidates` differ by at least this in some searched log value
#: (a factor 1.35: more than one step of the fine grid).
DISTINCT = 0.3


def batched_by_default() -> bool:
    """Whether the start search runs its grid points as one ``vmap`` batch: on an accelerator (GPU,
    TPU), where a batch of simulations of one mesh costs little more than one; on CPU they run in turn
    (measured faster, see :func:`search_start`; ``benchmarks/bench_gpu.py`` measures both)."""
    return jax.default_backend() != "cpu"


@jax.jit
def _batched_residuals(points, problem):
    return jax.vmap(lambda p: residuals(p, problem))(points)


def search_start(problem: FitProblem, y0, levels=SEARCH_LEVELS, searched=SEARCHED, *, progress=None,
                 start_loss=None, batched: bool | None = None):
    """The best point of the nested grids (see :func:`search_candidates`).
    Returns (unknowns, loss there, number of simulations)."""
    found, n_sims = search_candidates(problem, y0, levels, searched, progress=progress, start_loss=start_loss,
                                      batched=batched, k=1)
    if not found:
        return y0, None, n_sims
    return found[0][0], found[0][1], n_sims


def search_candidates(problem: FitProblem, y0, levels=SEARCH_LEVELS, searched=SEARCHED, *, progress=None,
                      start_loss=None, batched: bool | None = None, k: int = 1):
    """The best point of nested log grids around θ0: at each level, each searched parameter times
    each factor of the level (all combinations; the others as they are), centred on the best point so
    far. Why: the loss of a sticky mouth is V-shaped around the optimum and not convex far from it —
    a wrong glue/evaporation pair opens the lips in other frames and the zipper's stages (columns
    breaking in bursts) give it plateaus and local minima; measured on the synthetic target (60 fps),
    the loss along the glue strength is monotone within ±30 % of the optimum, so LM is started from
    a point of the finer grid (steps of 22 %).

    The points run one after the other through the residual function the fit compiles anyway (no
    compilation of its own): a batch of simulations under ``vmap`` was slower than the same runs in
    turn on XLA CPU (coarse mouth, 8 points: 11.2 s against 7.4 s; on the paper mouth the batch of 25
    had not finished after 45 min, ~4x its serial time). ``progress(i, n, loss)`` is called after
    each point. ``start_loss``: the loss at θ0 if known (the fit has it), so that θ0 is not run again.
    ``batched``: run each level's points as one ``vmap`` batch (default :func:`batched_by_default`:
    on an accelerator); the result is the same.

    ``k``: how many candidates to return — the best points of all those run, each differing from
    every better one by at least :data:`DISTINCT` in some searched log value (starts for LM in
    different basins: the loss has local minima where LM stops, see :func:`fitting.orchestrate.fit`).
    Returns ([(unknowns, loss), …] best first, number of simulations).
    """
    n_best = int(k)
    theta0, unravel = ravel_pytree(y0)
    idx = [i for i, n in enumerate(problem.names) if n in searched and PARAMETER_INFO[n].positive]
    if not idx or not levels:
        return [], 0
    batched = batched_by_default() if batched is None else bool(batched)
    best = np.asarray(theta0, dtype=np.float64)
    best_loss, n_sims = start_loss, 0
    seen = [] if start_loss is None else [(best.copy(), float(start_loss))]
    grids_per_level = []
    for factors in levels:
        logs = np.log(np.asarray(factors, dtype=np.float64))
        grids_per_level.append(np.meshgrid(*([logs] * len(idx)), indexing="ij"))
    n_total = sum(g[0].size for g in grids_per_level) - len(levels) + (start_loss is None)  # known centres
    for grids in grids_per_level:
        pts = np.repeat(best[None], grids[0].size, axis=0)
        for g, i in zip(grids, idx):
            pts[:, i] += g.ravel()
        if best_loss is not None:  # the centre is known already
            pts = pts[np.any(np.abs(pts - best[None]) > 1e-12, axis=1)]
        losses = np.empty(len(pts))
        if batched:
            stacked = jax.vmap(unravel)(jnp.asarray(pts, theta0.dtype))
            rs = np.asarray(_batched_residuals(stacked, problem), dtype=np.float64)
        for k, pt in enumerate(pts):
            if batched:
                r = rs[k]
            else:
                r = np.asarray(residuals(unravel(jnp.asarray(pt, theta0.dtype)), problem), dtype=np.float64)
            losses[k] = 0.5 * np.sum(r**2) if np.all(np.isfinite(r)) else np.inf
            n_sims += 1
            if progress is not None:
                progress(n_sims, n_total, losses[k])
        seen.extend((pt.copy(), float(loss)) for pt, loss in zip(pts, losses))
        j = int(np.argmin(losses))
        if best_loss is None or losses[j] < best_loss:
            best, best_loss = pts[j], float(losses[j])
    chosen: list[tuple[np.ndarray, float]] = []
    for pt, loss in sorted(seen, key=lambda e: e[1]):
        if len(chosen) == n_best or not np.isfinite(loss):
            break
        if all(np.max(np.abs(pt[idx] - c[idx])) >= DISTINCT for c, _ in chosen):
            chosen.append((pt, loss))
    return [(unravel(jnp.asarray(pt, theta0.dtype)), loss) for pt, loss in chosen], n_sims


def realigned_candidates(problem: FitProblem, candidates, realign, *, on_each=None):
    """The candidates [(unknowns, loss)] of :func:`search_candidates` and, for each, its point with
    the nuisances set anew by ``realign`` (natural values → values, e.g. the onset re-aligned to the
    video's first opening) and that point's loss: all together, best first (see
    :func:`fitting.orchestrate.fit`'s ``realign`` for why). A candidate that ``realign`` refuses
    (:class:`~fitting.errors.FitError`) or whose realigned point is not finite comes alone.
    ``on_each(values, loss, realigned loss)`` is called per realigned point. Returns (the list, the
    number of simulations: two per realigned point, its probe and its loss)."""
    out, n = [], 0
    for y, loss in candidates:
        out.append((y, loss))
        try:
            moved = unknowns(problem, realign(values_of(y)), jax.tree_util.tree_leaves(y)[0].dtype)
        except FitError:
            continue
        r = np.asarray(residuals(moved, problem), np.float64)
        n += 2
        new = 0.5 * float(np.sum(r**2)) if np.all(np.isfinite(r)) else np.inf
        if on_each is not None:
            on_each(values_of(moved), loss, new)
        if np.isfinite(new):
            out.append((moved, new))
    return sorted(out, key=lambda e: e[1]), n
