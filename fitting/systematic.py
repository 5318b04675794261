"""The measurement's systematic error in a fit: our render of the fitted mouth, measured the same way.

A fit's error has two parts. The scatter of the residuals from frame to frame is what
:mod:`fitting.covariance` sees. The other part is systematic: the video's curves are the soft
metrics' curves of the true mouth plus a measurement error δ(t) (the pixels, the OpenCV contours,
the frame times against the breaks), and the part of δ that lies along the Jacobian's columns is
absorbed into the parameters, leaving no trace in the residuals. Measured on 20 synthetic clips
through the whole render → OpenCV → fit chain (``benchmarks/coverage_study.py``), the fits came
back 0.5 % off in median but with the Newey–West standard errors of 0.2–0.6 %: ±2 SE covered the
truth in 85 % (glue strength) and 70 % (evaporation rate) of the clips, and the evaporation rate's
errors were mostly positive, a bias the residuals cannot show.

What this module adds is a parametric bootstrap of the measurement: render the *fitted* mouth,
measure the render with the same analysis, and linearise where a refit of it would move,
Δ = −J⁺ r*, with r* the residuals of the fitted parameters against that render's curves. A refit
of our own render moves by the measurement's systematic error at these parameters, which is the
error the fit of the video made, to first order, if the mouth is like the fitted one. One render
samples one camera, and the frame times against the breaks are much of δ: so K renders are made at
camera phases spread over a frame (:data:`PHASES`: the frames fall 0, 1/3 and 2/3 of a frame
earlier on the clip's clock), and their mean ΔΔᵀ is the systematic covariance, added to the
residuals' (:func:`fitting.covariance.standard_errors` with ``systematic=``).

Measured on 40 synthetic clips (``benchmarks/coverage_study.py``: true glue strength 0.04–0.16 and
evaporation rate 40–200 /s, fitted from 2× off, coarse mouth): ±2 SE covered the truth in 90 % of the
clips for the glue strength and 85 % for the evaporation rate, against 75 % and 62 % with the
Newey–West errors alone. The rule was set on the first 20 clips (one render at phase 0 gave 85 % and
85 %, the three phases 95 % and 90 %); the other 20, fitted afterwards, gave 85 % and 80 %. Four of
the 40 fits ended 11–28 % off in another basin of the loss (the start search and the three LM runs
missed the truth's), which no error bar from the end point can see: they are most of what is left.
Measured again after the lips method's change of every clip's curves (session 25), on 60 clips (the
40 and 20 more fitted afterwards): 93 % and 85 % (held-out 40–59: 95 % and 90 %), against 77 % and
70 % without this term; five fits in another basin, 8–54 % off.

Cost: K renders (a simulation, the hard rasteriser, the OpenCV extraction) and K Jacobians, once at
the end of a fit. Measured on the built-in demo (coarse mouth, 49 frames, the second of two runs of
each, one after the other): ``jaxlips fit`` 37.8 s end to end with this term, 36.1 s with
``--no-systematic``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxlips.lips.parameters import is_positive

from .covariance import standard_errors
from .errors import FitError
from .jacobian import residuals_and_jacobian
from .problem import FitProblem, make_problem, unknowns
from .result import RENDER_SUFFIX, FitResult
from .target import Target

__all__ = ["PHASES", "systematic_shifts", "systematic_covariance", "with_systematic", "add_systematic"]

#: Camera phases (fractions of a frame) of the bootstrap renders: spread evenly over one frame.
PHASES = (0.0, 1.0 / 3.0, 2.0 / 3.0)


def systematic_shifts(problem: FitProblem, values: dict[str, float],
                      measure: Callable[[dict[str, float], float, float], Target],
                      phases: Sequence[float] = PHASES,
                      on_render: Callable[[float, Target], None] | None = None) -> np.ndarray:
    """(K, P) shifts of the unknowns (log values for the positive parameters, in ``problem.names``
    order) that a refit of our render of ``values`` would make, one per camera phase.

    ``measure(values, phase, origin)``: the target curves of the mouth simulated at ``values`` from
    rest at the clip time ``origin`` (the problem's, ``problem.scene.time_origin``), rendered by a
    camera whose frames fall ``phase`` of a frame before the clip's frame grid, and measured as the
    video was (:func:`fitting.synthetic.synthetic_video` with ``start=origin``). The problem of each render is ``problem``'s
    (scene, fitted names, soft-metric and measurement settings) on that render's frames; only its data
    rows enter (a fit with priors' rows is not supported here). Each render's problem simulates as many
    frames as ``problem`` (at the least), so that a render measured on the clip's frames shares the
    fit's compiled Jacobian. ``on_render(phase, target)`` is called with each render's target."""
    if problem.num_penalty_rows:
        raise ValueError("systematic_shifts: a problem with prior rows (activation, glue profile) is not supported")
    dtype = jnp.float64 if jax.config.jax_enable_x64 else None
    shifts = []
    start = float(problem.scene.time_origin)
    for phase in phases:
        target = measure(values, float(phase), start)
        if on_render is not None:
            on_render(float(phase), target)
        origin = min(start, float(target.t[0]))
        p = make_problem(problem.scene, target, problem.names, tau=problem.tau, visible_gap=problem.visible_gap,
                         measurement=problem.work_width is not None, origin=origin,
                         count_weight=problem.count_weight, n_frames=problem.n_frames)
        res, jac = residuals_and_jacobian(p, unknowns(p, values, dtype))
        res, jac = np.asarray(res, np.float64), np.asarray(jac, np.float64)
        shifts.append(-np.linalg.lstsq(jac, res, rcond=None)[0])
    return np.stack(shifts)


def systematic_covariance(shifts: np.ndarray) -> np.ndarray:
    """(P, P) covariance of the measurement's systematic error: the mean ΔΔᵀ of the (K, P) shifts."""
    shifts = np.atleast_2d(np.asarray(shifts, np.float64))
    return shifts.T @ shifts / shifts.shape[0]


def with_systematic(result: FitResult, problem: FitProblem, shifts: np.ndarray) -> FitResult:
    """``result`` with standard errors and correlations that add the systematic covariance of the
    (K, P) ``shifts`` (:func:`systematic_shifts`) to the residuals' (its ``stderr_method``, from the
    result's own Jacobian and residuals). Its method is suffixed :data:`fitting.result.RENDER_SUFFIX`, and its ``extra``
    holds the systematic part alone (``stderr_systematic``, natural units), the renders' count and
    their shifts (``systematic_shifts``, K lists in ``names`` order)."""
    shifts = np.atleast_2d(np.asarray(shifts, np.float64))
    names = result.names
    if shifts.shape[1] != len(names):
        raise ValueError(f"{shifts.shape[1]} shifts per render for {len(names)} fitted values")
    sys_cov = systematic_covariance(shifts)
    method = result.stderr_method.removesuffix(RENDER_SUFFIX)  # the residuals' part (once, if called again)
    stderr, corr = standard_errors(result.jacobian, result.residuals, names, result.values, is_positive,
                                   method=method, blocks=problem.num_blocks,
                                   penalty_rows=problem.num_penalty_rows, systematic=sys_cov)
    sys_se = np.sqrt(np.diag(sys_cov))
    extra = dict(result.extra)
    extra["stderr_systematic"] = {n: float(result.values[n] * sys_se[i] if is_positive(n) else sys_se[i])
                                  for i, n in enumerate(names)}
    extra["systematic_renders"] = int(shifts.shape[0])
    extra["systematic_shifts"] = shifts.tolist()  # (K, P): log values for the positive parameters
    return dataclasses.replace(result, stderr=stderr, correlation=corr,
                               stderr_method=method + RENDER_SUFFIX, extra=extra)


def add_systematic(result: FitResult, problem: FitProblem,
                   measure: Callable[[dict[str, float], float, float], Target]) -> tuple[FitResult, str | None]:
    """:func:`with_systematic` of the shifts of :func:`systematic_shifts`, or ``result`` as it is
    when a render of the fitted mouth cannot be measured (the analysis finds no opening in it: a
    :class:`~fitting.errors.FitError`), with ``extra["systematic_error"]`` saying why; the fit is not
    lost for it. ``extra["systematic_frames"]`` records each render's measured frames: their number and
    the camera's phase as measured, (the fit's first frame time − the render's) × frame rate, against
    the fit's frames. Returns (result, that message or None)."""
    fps, t0 = float(problem.scene.fps), float(problem.t[0])
    frames = []

    def record(phase, target):
        frames.append({"phase": phase, "frames": int(len(target.t)),
                       "measured_phase": round((t0 - float(target.t[0])) * fps, 6)})

    try:
        shifts = systematic_shifts(problem, result.values, measure, on_render=record)
    except FitError as exc:
        msg = f"not added: a render of the fitted mouth could not be measured ({exc})"
        return dataclasses.replace(result, extra={**result.extra, "systematic_error": msg}), msg
    out = with_systematic(result, problem, shifts)
    extra = {**out.extra, "systematic_frames": {"fit": int(len(problem.t)), "renders": frames}}
    return dataclasses.replace(out, extra=extra), None
