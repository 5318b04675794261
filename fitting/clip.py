"""The whole clip: every opening and closure of a video fitted at once, with one glue strength and one
evaporation rate, and a muscle activation a(t) over the clip as the nuisance.

A break at one instant measures only the product g·s(M(t)) there; breaks at several times of one clip,
each at its own moisture M(t) = M₀ − φt, separate g from φ. The model follows a mouth past its first
opening: the activation is a rectified cubic B-spline, a(t) = w·softplus(Σ c_k B_k(t)/w)
(:meth:`~jaxlips.lips.activation.ActivationCurve.rectified_spline`, :data:`KNOTS_PER_SECOND` knots
per second: a(t) > 0, and it can fall from a full pull to a closed mouth within one knot spacing), the lips
close under the tissue's elasticity when it falls, touch (contact) and their saliva re-forms
(:mod:`jaxlips.lips.contact`). The Jacobian is forward mode with every tangent batched
(:mod:`fitting.jacobian`): 2 + K columns (measured by ``benchmarks/bench_whole_clip.py``: 22 columns
of the 3 s clip, 30× a forward run). Following each knot's column only for a while after its support
(restarting from kept states) took 1/1.63 of that at the clip's true activation with 2e-4 error, but
missed 60 % of a knot's column at a fit's start, where a closure did not heal and the knot moved the
residuals 1.5 s later: the mouth's memory is not bounded, so that was removed again.

The steps (:func:`fit_whole_clip`):

1. **Knots and their start** (:func:`activation_knots`, :func:`start_activation`): knots every
   1/:data:`KNOTS_PER_SECOND` s from before the simulation's start (at rest, :data:`REST_LEAD` s
   before the clip's first frame) to past its end; the start values are the least-squares spline of
   the video's own height curve, height(t + :data:`LAG`)/H₁ − :data:`CLOSED` (H₁ the non-sticky
   model's height at full activation, one simulation, :func:`full_activation_height`; the offset puts
   the spline below 0 where the mouth is closed, so that a ≈ 0 there and the lips touch).
2. **Non-sticky activation fit**: a(t) alone on the non-sticky model (no glue: its height follows the
   pull at once, a problem that is cheap to reason about and has no breaking to get wrong). Its result
   is also the comparison of the paper: the non-sticky model with the same activation freedom.
3. **The sticky fit**: glue strength, evaporation rate and a(t) together, from the best point of the
   start search's coarse grid of the two saliva parameters where each point has its own activation
   (:func:`matched_start_search`: the video's height through that point's static response,
   :func:`opening_response`, at a few lags, :data:`START_LAGS`), then Levenberg–Marquardt
   (:func:`fitting.orchestrate.fit`), after :data:`ACTIVATION_STEPS` steps on a(t) alone at that point
   (measured on the synthetic clip of ``benchmarks/bench_whole_clip.py``, start 2× off: without them
   the joint fit stopped at glue −35 %, evaporation +118 %, neither within 2 SE; with them −24 %,
   +9 %, both within 2 SE; LM stalls there, rejecting its steps, at loss 0.87 against the truth's
   0.02). Not from step 2's a(t): the non-sticky model opens under a pull
   the glue withstands, so its fitted a(t) is too weak for a sticky mouth (on a synthetic clip the
   non-sticky fit took two of three syllables' knots to ~0.03, and no point of the grid then opened:
   losses 15–17 everywhere, the search's best a tie at a corner where LM had no gradient).

The muscle gain is *not* fitted with a(t): the muscles' force is gain · a(t) · pattern, so the gain
and the activation's overall scale are one direction the curves cannot separate (the Jacobian would be
exactly singular); the gain stays at the scene's value and a(t) carries the scale.

Smoothness: the residuals get rows ω·(c_{k−1} − 2c_k + c_{k+1}) (:data:`SMOOTHNESS` = ω), a penalty
Levenberg–Marquardt sees; they enter the error bars as a prior (:func:`fitting.covariance.covariance`,
``penalty_rows``).

Per opening (:func:`openings_report`): when it started (the simulated and the measured curve), its
largest simulated and measured widths, and the moisture at its start M(t) = M₀ − φt.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import jax.numpy as jnp
import numpy as np

from jaxlips.lips.activation import ActivationCurve, bspline_basis

from .errors import FitError
from .problem import FitProblem, fit_scene, make_problem, simulated_curves, unknowns
from .target import Target
from .window import MIN_WIDTH, is_open

__all__ = [
    "KNOTS_PER_SECOND", "SMOOTHNESS", "LAG", "REST_LEAD", "CLOSED", "RESPONSE_LEVELS", "START_LAGS",
    "START_ROUGHNESS", "MIN_OPEN_HEIGHT", "ACTIVATION_STEPS", "WHOLE_CLIP_NAMES", "activation_knots",
    "start_activation", "smooth_spline", "knot_values", "full_activation_height", "opening_response",
    "matched_start_search", "spline_scene",
    "whole_clip_problem", "fit_whole_clip", "openings_report",
]

#: knots of the activation spline per second of clip (speech: 3–6 syllables per second)
KNOTS_PER_SECOND = 5.0
#: ω of the activation's roughness rows
SMOOTHNESS = 0.05
#: seconds the mouth's height lags the muscles' pull (the tissue's response, damping 80 /s)
LAG = 0.03
#: seconds simulated at rest before the clip's first frame (the first frame may already be moving)
REST_LEAD = 0.2
#: the start spline's value where the mouth is closed (below 0: a = 0.01·softplus(−5) = 7e-5, a pull
#: weak enough for the lips to touch within the ~1.5 µm where their saliva re-forms)
CLOSED = 0.05
#: activation levels of :func:`opening_response`
RESPONSE_LEVELS = (0.1, 0.2, 0.35, 0.5, 0.75, 1.0, 1.4, 2.0)
#: lags (s) of the activation before the height :func:`matched_start_search` tries: a sticky mouth opens
#: later after its pull than a non-sticky one (:data:`LAG`), as the force must first break the saliva. On
#: a synthetic clip (glue 0.08, evaporation 20 /s) the loss at the truth with the matched activation was
#: 8.3 / 4.5 / 3.2 / 5.5 at lags 0.03 / 0.07 / 0.11 / 0.15 s (0.02 with the true activation)
START_LAGS = (0.03, 0.07, 0.11)
#: μ of :func:`start_activation`'s roughness penalty μ‖D²c‖² through a response (20 grid points per
#: knot; on the synthetic clip of :data:`START_LAGS` the loss at the truth at lags 0.03/0.07/0.11 s was
#: 9.3/5.7/7.6 without it, 8.3/3.7/4.4 with 0.1, 9.0/4.6/3.2 with 1: smoother, but closed frames
#: then kept a pull)
START_ROUGHNESS = 0.1
#: Levenberg–Marquardt steps on the activation alone at the matched start's saliva before the joint fit
ACTIVATION_STEPS = 6
#: a soft height (/W) above this is an open mouth for :func:`start_activation`'s response
MIN_OPEN_HEIGHT = 2e-3
#: what the sticky fit of a whole clip fits
WHOLE_CLIP_NAMES = ("glue_strength", "evaporation_rate", "activation")


def activation_knots(target: Target, knots_per_second: float = KNOTS_PER_SECOND) -> tuple[float, float, int]:
    """(first knot time, spacing, number of knots) of the spline covering the simulation of ``target``:
    from one spacing before its rest start (:data:`REST_LEAD` s before the first frame) to two past
    its last frame."""
    if not (math.isfinite(knots_per_second) and knots_per_second > 0):
        raise FitError(f"knots per second must be a positive number, got {knots_per_second}")
    h = 1.0 / float(knots_per_second)
    first = target.start - REST_LEAD - h
    k = int(math.ceil((target.end + 2 * h - first) / h)) + 1
    return float(first), h, max(k, 4)


def full_activation_height(mesh, *, fps: float, dtype=jnp.float32, dt_max: float | None = None,
                           work_width: float | None = None) -> float:
    """H₁: the non-sticky model's soft height (/W) after 0.6 s at full activation (one ramp)."""
    _, heights = opening_response(mesh, fps=fps, scenario="nonsticky", levels=(1.0,), dtype=dtype, dt_max=dt_max,
                                  work_width=work_width)
    return float(heights[0])


def opening_response(mesh, *, fps: float, scenario: str = "single", levels=RESPONSE_LEVELS, dtype=jnp.float32,
                     dt_max: float | None = None, work_width: float | None = None, **params):
    """The model's static response for :func:`start_activation`: (levels (L,), heights (L,) /W) — the
    soft height after 0.6 s at each activation level (one 0.2 s ramp from rest) of ``scenario`` with
    ``params`` (a sticky mouth's glue strength and evaporation rate: its saliva holds the lips shut
    under a weak pull and, partly broken, lets them open less than the non-sticky model's)."""
    scene = fit_scene(scenario, mesh, fps=fps, dtype=dtype, dt_max=dt_max, rise=0.2, **params)
    n = int(round(0.6 * fps))
    probe = Target(t=np.arange(1, n + 1) / fps, values=np.full((3, n), 1e-3), count=np.ones(n, int),
                   source="probe", work_width=work_width or 200.0)
    p = make_problem(scene, probe, ("muscle_gain",), measurement=work_width is not None)
    gain = float(scene.muscles.gain)
    heights = [float(np.asarray(simulated_curves(p, unknowns(p, {"muscle_gain": a * gain}))[1][2])[-1])
               for a in levels]
    return np.asarray(levels, np.float64), np.asarray(heights)


def start_activation(target: Target, times: np.ndarray, full_height, lag: float = LAG) -> np.ndarray:
    """Start values (K,) of the rectified spline with knots ``times`` (uniform): the least-squares
    cubic spline of a(height(t + ``lag``)) − :data:`CLOSED` on a fine grid (the height 0 before the
    first frame and after the last: the mouth at rest). Through a response the grid covers every
    knot's support and a roughness penalty (:data:`START_ROUGHNESS`) is added: a sticky response's a(h)
    jumps where the saliva breaks, and the end knots, barely inside a shorter grid, took values up to
    1.9 (a pull after the last frame). ``full_height``: H₁, a(h) = h/H₁ (the
    non-sticky model's height at full activation, :func:`full_activation_height`), or a response
    (levels, heights) of :func:`opening_response`, a(h) its inverse (a = 0 where the mouth is closed;
    an open frame's a at least the highest level that left the model closed)."""
    times = np.asarray(times, np.float64)
    h = times[1] - times[0]
    # the non-sticky start (H₁) on the knots well inside the clip; through a response over every knot's
    # support (see below)
    grid = np.linspace(times[1], times[-3], 20 * len(times)) if np.ndim(full_height) == 0 else \
        np.linspace(times[0], times[-1], 20 * len(times))
    height = np.interp(grid + lag, target.t, target.values[2], left=0.0, right=0.0)
    if np.ndim(full_height) == 0:
        if not full_height > 0:
            raise FitError("the non-sticky model does not open at full activation: cannot start the activation")
        a = height / float(full_height)
    else:
        levels, heights = (np.asarray(v, np.float64) for v in full_height)
        if not np.any(heights > MIN_OPEN_HEIGHT):
            raise FitError("the model does not open at any activation level: cannot start the activation")
        shut = np.flatnonzero(heights <= MIN_OPEN_HEIGHT)
        if len(shut):  # from the strongest pull that left it shut (height 0 there)
            lv, hv = levels[shut[-1]:], np.concatenate([[0.0], heights[shut[-1] + 1:]])
        else:
            lv, hv = np.concatenate([[0.0], levels]), np.concatenate([[0.0], heights])
        hv = np.maximum.accumulate(hv)
        keep = np.concatenate([[True], np.diff(hv) > 0])
        lv, hv = lv[keep], hv[keep]
        slope = (lv[-1] - lv[-2]) / (hv[-1] - hv[-2]) if len(hv) > 1 else 1.0
        a = np.where(height > hv[-1], lv[-1] + slope * (height - hv[-1]), np.interp(height, hv, lv))
        a = np.where(height > MIN_OPEN_HEIGHT, a, 0.0)
    if np.ndim(full_height) == 0:
        basis = np.asarray(bspline_basis((grid[:, None] - times[None]) / h))
        return np.linalg.lstsq(basis, a - CLOSED, rcond=None)[0]
    # a(h) of a response jumps where the saliva breaks: unpenalised, the spline rings
    return smooth_spline(grid, a - CLOSED, times, START_ROUGHNESS)


def smooth_spline(grid: np.ndarray, goal: np.ndarray, times: np.ndarray, roughness: float) -> np.ndarray:
    """Coefficients (K,) of the cubic B-spline with uniform knots ``times`` (K,) that fits ``goal`` (G,)
    on ``grid`` (G,) by least squares with the roughness penalty ``roughness``·‖D²c‖² (second
    differences of the coefficients)."""
    times = np.asarray(times, np.float64)
    basis = np.asarray(bspline_basis((np.asarray(grid, np.float64)[:, None] - times[None]) / (times[1] - times[0])))
    d2 = np.diff(np.eye(len(times)), 2, axis=0)
    return np.linalg.solve(basis.T @ basis + roughness * d2.T @ d2, basis.T @ np.asarray(goal, np.float64))


def knot_values(values: dict, k: int) -> np.ndarray:
    """The activation's K knot values from a fit's values by name (``activation[0]`` … ``activation[K-1]``)."""
    return np.array([values[f"activation[{i}]"] for i in range(k)])


def matched_start_search(problem: FitProblem, target: Target, mesh, times, start: dict, *, fps: float,
                         scenario: str = "single", factors=None, lags=START_LAGS, dtype=jnp.float32,
                         dt_max: float | None = None, say=lambda s: None):
    """The sticky stage's start: on the coarse grid of the start search (each of glue strength and
    evaporation rate times each factor of the first level of :data:`fitting.search.SEARCH_LEVELS`),
    each point with its own activation, :func:`start_activation` through that point's
    :func:`opening_response` at each lag of ``lags`` (the best kept) — not one activation for all, as
    the non-sticky stage's fit would give: the glue holds the lips shut under the pull that opens a
    non-sticky mouth, so on a synthetic clip every point of the grid at the non-sticky activation stayed nearly shut (losses 15–17, the
    truth's 0.02 with its own activation). Returns (values, loss, simulations)."""
    from .problem import loss
    from .search import SEARCH_LEVELS

    factors = SEARCH_LEVELS[0] if factors is None else factors
    best, n = None, 0
    for fg in factors:
        for fp in factors:
            point = {"glue_strength": start["glue_strength"] * fg, "evaporation_rate": start["evaporation_rate"] * fp}
            response = opening_response(mesh, fps=fps, scenario=scenario, dtype=dtype, dt_max=dt_max,
                                        work_width=target.work_width, **point)
            n += len(response[0])
            for lag in lags:
                try:
                    c = start_activation(target, times, response, lag=lag)
                except FitError:
                    break
                value = loss(unknowns(problem, {**point, "activation": c}), problem)
                n += 1
                if np.isfinite(value) and (best is None or value < best[1]):
                    best = ({**point, "activation": c}, float(value))
                    say(f"  matched start: loss {value:.6e} at glue_strength={point['glue_strength']:.5g}, "
                        f"evaporation_rate={point['evaporation_rate']:.5g}, lag {lag:g} s")
    if best is None:
        raise FitError("no point of the start grid opens the sticky model: give other --start values")
    return best[0], best[1], n


def spline_scene(scene, start: float, spacing: float, values):
    """``scene`` with its muscles driven by the rectified spline (onset 0: knot times are clip times)."""
    curve = ActivationCurve.rectified_spline(start, spacing, values, dtype=scene.dtype)
    muscles = dataclasses.replace(scene.muscles.with_curve(curve), onset=jnp.zeros_like(scene.muscles.onset))
    return dataclasses.replace(scene, muscles=muscles)


def whole_clip_problem(scenario: str, mesh, target: Target, *, fps: float, names=WHOLE_CLIP_NAMES,
                       coefficients=None, knots_per_second: float = KNOTS_PER_SECOND,
                       smoothness: float = SMOOTHNESS, dtype=jnp.float32, dt_max: float | None = None,
                       weights=(1.0, 1.0, 1.0), params: dict | None = None) -> FitProblem:
    """The fit problem of the whole ``target`` for ``scenario`` with a rectified-spline activation
    (start values ``coefficients``, default all 0: a ≈ 0.007), simulated from rest :data:`REST_LEAD` s
    before its first frame; ``params``: scalar parameters of the scene (those not fitted keep them)."""
    first, h, k = activation_knots(target, knots_per_second)
    c = np.zeros(k) if coefficients is None else np.asarray(coefficients, np.float64)
    if c.shape != (k,):
        raise FitError(f"the activation needs {k} coefficients, got {c.shape}")
    base = fit_scene(scenario, mesh, fps=fps, dtype=dtype, dt_max=dt_max, **(params or {}))
    scene = spline_scene(base, first, h, c)
    origin = float(np.floor(1e3 * (target.start - REST_LEAD)) / 1e3)
    return make_problem(scene, target, names, origin=origin, smoothness=smoothness, weights=weights)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    out, start = [], None
    for i, v in enumerate(list(mask) + [False]):
        if v and start is None:
            start = i
        elif not v and start is not None:
            out.append((start, i))
            start = None
    return out


def openings_report(result, target: Target, *, initial_moisture: float = 100.0) -> list[dict]:
    """Per measured opening of the clip: its start (s, measured and simulated), its largest measured
    and simulated widths (/W), and the fitted moisture at the simulated start M₀ − φt."""
    width_v, width_s = target.values[1], np.asarray(result.fitted[1])
    measured = _runs(is_open(target.count, width_v))
    simulated = _runs(width_s > MIN_WIDTH)
    phi = float(result.values.get("evaporation_rate", float("nan")))
    out = []
    for a, b in measured:
        near = [s for s in simulated if s[0] < b + 3 and s[1] > a - 3]
        t_sim = float(target.t[near[0][0]]) if near else None
        out.append({
            "start_measured": float(target.t[a]),
            "start_simulated": t_sim,
            "width_measured": float(width_v[a:b].max()),
            "width_simulated": float(width_s[a:b].max()),
            "moisture_at_start": None if t_sim is None else max(initial_moisture - phi * t_sim, 0.0),
        })
    return out


def fit_whole_clip(target: Target, mesh, *, fps: float, scenario: str = "single", start: dict | None = None,
                   knots_per_second: float = KNOTS_PER_SECOND, smoothness: float = SMOOTHNESS,
                   dtype=jnp.float32, dt_max: float | None = None, max_steps: int = 30, tolerance: float = 1e-3,
                   search: bool = True, starts: int = 1, blur: float = 0.0, covariance_method: str | None = None,
                   prefit_steps: int = 8, activation_steps: int = ACTIVATION_STEPS, nonsticky: bool = True,
                   progress: bool = True, broyden: int = 0):
    """Fit the whole ``target`` (module doc). Returns (sticky result, non-sticky result or None, the
    sticky problem); the sticky result's ``extra`` holds the knots, the openings' report and the
    non-sticky comparison. ``nonsticky=False`` skips step 2 of the module doc (the non-sticky stage: no
    comparison, and the sticky fit starts from the height's spline). ``broyden``: Broyden updates of
    the Jacobian between true ones in every LM run (:func:`fitting.solver.least_squares`; 0: none).
    Measured on the synthetic clip of ``benchmarks/bench_whole_clip.py`` (``--broyden 3`` against 0,
    side by side, one core each): the fit took 246 s against 396 s, but each stage's fixed number of
    steps ended higher — the non-sticky stage at loss 22.7 against 7.0 (its L2 ratio then 4.8 against
    3.1, the non-sticky side under-fitted), the joint fit at 1.54 against 0.87 — so it is off."""
    from .covariance import DEFAULT_METHOD
    from .orchestrate import fit

    method = covariance_method or DEFAULT_METHOD
    say = (lambda s: print(s, file=sys.stderr, flush=True)) if progress else (lambda s: None)
    t0 = time.perf_counter()
    first, h, k = activation_knots(target, knots_per_second)
    times = first + h * np.arange(k)
    h1 = full_activation_height(mesh, fps=fps, dtype=dtype, dt_max=dt_max, work_width=target.work_width)
    c0 = start_activation(target, times, h1)
    say(f"whole clip: {target.start:g}-{target.end:g} s, activation a spline of {k} knots every {h:g} s "
        f"(start from the video's height over H1 = {h1:.3g} W)")
    tol = dict(rtol=tolerance, atol=tolerance)
    ns, c_ns = None, c0
    if nonsticky:
        ns_problem = whole_clip_problem("nonsticky", mesh, target, fps=fps, names=("activation",), coefficients=c0,
                                        knots_per_second=knots_per_second, smoothness=smoothness, dtype=dtype,
                                        dt_max=dt_max)
        say("step 1: the activation on the non-sticky model")
        ns = fit(ns_problem, {"activation": c0}, max_steps=min(prefit_steps, max_steps), search=False,
                 progress=progress, covariance_method=method, broyden=broyden, **tol)
        c_ns = knot_values(ns.values, k)
    problem = whole_clip_problem(scenario, mesh, target, fps=fps, coefficients=c_ns,
                                 knots_per_second=knots_per_second, smoothness=smoothness, dtype=dtype, dt_max=dt_max)
    say("step 2: glue strength, evaporation rate and the activation on the sticky model")
    values = {"glue_strength": 0.08, "evaporation_rate": 100.0, "activation": c_ns, **(start or {})}
    matched = search and "activation" not in (start or {})
    if matched:  # each grid point with its own activation
        t1 = time.perf_counter()
        values, found, n = matched_start_search(problem, target, mesh, times, values, fps=fps, scenario=scenario,
                                                dtype=dtype, dt_max=dt_max, say=say)
        say(f"  matched start search: best of {n} simulations, loss {found:.6e} ({time.perf_counter() - t1:.0f} s)")
        if activation_steps > 0:
            saliva = {k2: values[k2] for k2 in ("glue_strength", "evaporation_rate")}
            held = whole_clip_problem(scenario, mesh, target, fps=fps, names=("activation",),
                                      coefficients=values["activation"], knots_per_second=knots_per_second,
                                      smoothness=smoothness, dtype=dtype, dt_max=dt_max, params=saliva)
            say(f"  the activation alone at that point ({activation_steps} steps)")
            pre = fit(held, {"activation": values["activation"]}, max_steps=activation_steps, search=False,
                      progress=progress, covariance_method=method, broyden=broyden, **tol)
            values["activation"] = knot_values(pre.values, k)
    result = fit(problem, values, max_steps=max_steps, search=search and not matched, starts=starts, blur=blur,
                 progress=progress, covariance_method=method, broyden=broyden, **tol)
    l2s = result.l2()
    openings = openings_report(result, target, initial_moisture=float(problem.scene.moisture.initial))
    grid = np.linspace(float(problem.scene.time_origin), target.end, 400)

    def curve(r):
        c = knot_values(r.values, k)
        return np.asarray(ActivationCurve.rectified_spline(first, h, c, dtype=dtype)(grid))

    m0 = float(problem.scene.moisture.initial)
    result.extra["clip_curves"] = {
        "t": grid.tolist(), "activation": curve(result).tolist(),
        "activation_nonsticky": None if ns is None else curve(ns).tolist(),
        "moisture": np.maximum(m0 - result.values["evaporation_rate"] * grid, 0.0).tolist(),
        "breaks": [o["start_simulated"] for o in openings],
    }
    result.extra.update({
        "whole_clip": True,
        "activation_knots": {"start": first, "spacing": h, "count": k},
        "full_activation_height": h1,
        "simulation_start": float(problem.scene.time_origin),
        "openings": openings,
        "whole_clip_wall_time_s": time.perf_counter() - t0,
    })
    if ns is not None:
        l2n = ns.l2()
        result.extra.update({
            "nonsticky": {"values": ns.values, "l2": l2n, "converged": ns.converged, "message": ns.message},
            "l2_ratio_nonsticky_over_sticky": {m: (l2n[m] / l2s[m] if l2s[m] > 0 else None) for m in l2s},
            "l2_sum_ratio_nonsticky_over_sticky": sum(l2n.values()) / max(sum(l2s.values()), 1e-300),
        })
    return result, ns, problem
