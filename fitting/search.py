"""Searches in the saliva parameters without derivatives: the start search (the best points of nested
log grids before LM) and the valley search (a pattern search from an end of LM, for the polish of
:func:`fitting.orchestrate.fit`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxlips.lips.parameters import PARAMETER_INFO

from .errors import FitError
from .problem import FitProblem, loss as point_loss, residuals, unknowns, values_of

__all__ = ["search_start", "search_candidates", "valley_search", "batched_by_default",
           "SEARCH_LEVELS", "SEARCHED", "DISTINCT", "VALLEY_SCALES", "VALLEY_RADII", "VALLEY_DIRECTIONS",
           "VALLEY_MARGIN", "VALLEY_MAX_SIMULATIONS", "VALLEY_REACH"]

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


#: :func:`valley_search`'s unit step in log value per parameter (2 % in glue, 5 % in evaporation: on
#: one opening the evaporation rate is the less determined of the two, see
#: :func:`fitting.orchestrate.fit`'s ``polish``).
VALLEY_SCALES = {"glue_strength": 0.02, "evaporation_rate": 0.05}
#: Its poll radii (units of :data:`VALLEY_SCALES`): 1 first; when a poll finds nothing lower, 3, then 0.5.
VALLEY_RADII = (1.0, 3.0, 0.5)
#: Points per poll, evenly around the circle (8 and 16, tried on the ends of the preset videos of
#: ``benchmarks/preset_recovery.py``, found nothing lower on one of them where 12 did).
VALLEY_DIRECTIONS = 12
#: A move must lower the loss by this share.
VALLEY_MARGIN = 1e-3
#: Simulations at most.
VALLEY_MAX_SIMULATIONS = 150
#: How far it may go from its start, in log value per parameter (a factor 1.5; the misses it is for
#: lay within 0.3 of the truth in log evaporation, 0.07 in log glue).
VALLEY_REACH = 0.4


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
                      start_loss=None, batched: bool | None = None, k: int = 1, realign=None):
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
    ``realign`` (natural values → values, e.g. the onset re-aligned to a video's first opening: see
    :func:`fitting.orchestrate.fit`): each grid point is
    set anew by it before its loss (one simulation more a point: the realignment's probe), so that
    the grid compares the saliva pairs each at its own onset; a point it refuses is run as it is.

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
    if realign is not None:  # and a probe a point
        n_total = 2 * n_total - (start_loss is None)
    for grids in grids_per_level:
        pts = np.repeat(best[None], grids[0].size, axis=0)
        for g, i in zip(grids, idx):
            pts[:, i] += g.ravel()
        if best_loss is not None:  # the centre is known already
            pts = pts[np.any(np.abs(pts - best[None]) > 1e-12, axis=1)]
        for j in range(len(pts) if realign is not None else 0):
            n_sims += 1  # the realignment's probe
            try:
                moved = unknowns(problem, realign(values_of(unravel(jnp.asarray(pts[j], theta0.dtype)))), theta0.dtype)
            except FitError:  # refused: run as it is
                continue
            pts[j] = np.asarray(ravel_pytree(moved)[0], np.float64)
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


def valley_search(problem: FitProblem, y, loss: float, scales=None, *, radii=VALLEY_RADII,
                  directions: int = VALLEY_DIRECTIONS, max_simulations: int = VALLEY_MAX_SIMULATIONS,
                  reach: float = VALLEY_REACH, progress=None):
    """A pattern search in the plane of the saliva parameters' logs from ``y`` (an end of LM, loss
    ``loss``), the other unknowns held: poll ``directions`` points on a circle of radius ρ (in units
    of ``scales``, name → log step, default :data:`VALLEY_SCALES`), move to the lowest if it is
    lower, and go on along that direction, doubling the step while the loss falls; then poll again
    from there. ρ is ``radii[0]``; when a poll finds nothing lower the next radius is tried, and a move
    goes back to the first. The search ends when no radius finds a lower point, or after
    ``max_simulations``. It stays within ``reach`` (log) of ``y`` in each parameter: on a clip that
    does not determine the two (one opening of a real mouth) the valley runs on without end.
    Why: see :func:`fitting.orchestrate.fit`'s ``polish``. ``progress(n_simulations, loss)`` after each
    move. Returns (unknowns, loss, number of simulations)."""
    scales = VALLEY_SCALES if scales is None else scales
    names = [n for n in problem.names if n in scales and PARAMETER_INFO[n].positive]
    if len(names) != 2:
        return y, loss, 0
    dtype = jax.tree_util.tree_leaves(y)[0].dtype
    base = values_of(y)
    step = np.asarray([scales[n] for n in names], np.float64)
    angles = 2 * np.pi * np.arange(directions) / directions
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    n_sims = 0

    def at(u):
        return unknowns(problem, {**base, **{n: base[n] * float(np.exp(step[k] * u[k])) for k, n in enumerate(names)}},
                        dtype)

    def loss_at(u):
        nonlocal n_sims
        if np.any(np.abs(step * u) > reach):  # beyond its reach: not run
            return np.inf
        n_sims += 1
        return point_loss(at(u), problem)

    u, best = np.zeros(2), float(loss)
    k = 0  # index into radii
    while k < len(radii) and n_sims + directions <= max_simulations:
        rho = radii[k]
        polled = [(loss_at(u + rho * d), d) for d in ring]
        value, d = min(polled, key=lambda e: e[0])
        if not value < best * (1 - VALLEY_MARGIN):
            k += 1
            continue
        u, best, k = u + rho * d, value, 0
        h = 2 * rho
        while n_sims < max_simulations:  # along the direction that worked, doubling
            trial = loss_at(u + h * d)
            if not trial < best * (1 - VALLEY_MARGIN):
                break
            u, best, h = u + h * d, trial, 2 * h
        if progress is not None:
            progress(n_sims, best)
    return (at(u) if np.any(u != 0) else y), best, n_sims

