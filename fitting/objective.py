"""The fit's objective: simulated soft metric curves minus a video's curves, on the video's times.

Parameters are fitted in an unconstrained space: positive ones (glue strength, evaporation rate,
muscle gain) as their logarithm, the onset time as itself. Nuisance parameters, and why:

* ``onset`` (s) — when the muscles start pulling, relative to the first video frame. A video does not
  start at the instant the mouth starts to open, and without a time shift no parameter of the
  saliva can match the curves' timing.
* ``muscle_gain`` — the muscles' strength (m/s², force per unit nodal mass). A real mouth opens wider
  or narrower, faster or slower than our default; the final height is set by the pull, not by the
  glue, so it must be free for the glue to be judged on the *shape* of the opening (zipper vs all at
  once).

Measurement model: the analysis sees an opening slightly smaller than the soft metrics' geometric
gap — about a pixel of its work image (``Target.work_width``) in height and in width
(thresholded, median-blurred edges; ``benchmarks/calibrate_soft_metrics.py`` measures it on hard
renders: :data:`MEASUREMENT_INSET_PX`). The simulated curves are passed through
``x ↦ x − d (1 − exp(−x/d))`` with d the inset in metric units (≈ x − d for openings larger than d,
smoothly 0 for closed lips), so a fit compares like with like at any video resolution.

Residual vector: for each metric m in (area, width, height), (sim_m(t_k) − video_m(t_k)) · w_m / s_m
stacked over the T video frames, where s_m is the largest value of the video's curve and w_m a user
weight (default 1). The simulation keeps one state per video-rate frame of the scene (``scene.fps``);
its curves, with the closed mouth at t = 0 prepended, are interpolated linearly to the video's times.

Derivatives: :func:`residual_function` wraps the residuals in a ``jax.custom_jvp`` whose rule builds
the whole Jacobian by forward-mode ``jvp`` along each parameter direction in turn (``lax.map``), so that
``jax.linearize`` (optimistix's ``jac="fwd"``) stores only the small (3T × P) Jacobian rather than
every linearisation point of the time loop: memory stays flat in the number of steps. The P tangents
go through the simulation batched (``vmap``; ``tangents="map"`` runs them one after the other, which
measured slower on every mouth mesh: :data:`VMAP_MAX_ELEMENTS`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from jaxlips.render import VISIBLE_GAP, MouthOutline, profile_metrics
from jaxlips.scene import Scene, simulate

from ._errors import FitError
from .target import FITTED_METRICS, Target

__all__ = [
    "PARAMETERS",
    "OPENING_RISE",
    "fit_scene",
    "measured",
    "MEASUREMENT_INSET_PX",
    "FitProblem",
    "make_problem",
    "simulated_curves",
    "start_values",
    "DEFAULT_START",
    "residuals",
    "residual_function",
    "to_theta",
    "from_theta",
]


@dataclass(frozen=True)
class ParameterSpec:
    """A fittable parameter: ``log`` if fitted as log(value) (value > 0); ``unit`` for reports."""

    name: str
    log: bool
    unit: str
    description: str


PARAMETERS: dict[str, ParameterSpec] = {
    "glue_strength": ParameterSpec("glue_strength", True, "", "glue strength g of the (base) saliva layer"),
    "evaporation_rate": ParameterSpec("evaporation_rate", True, "1/s", "moisture loss φ in M(t) = M0 − φ t"),
    "onset": ParameterSpec("onset", False, "s", "time the muscles start to pull, after the first frame"),
    "muscle_gain": ParameterSpec("muscle_gain", True, "m/s^2", "muscle force per unit nodal mass"),
    "lambda_max": ParameterSpec("lambda_max", True, "", "largest breaking stretch λ_max"),
}


#: Muscle activation ramp (s) of the fitted scenes. The presets ramp in 0.25 s, so the lips tear open
#: within two or three frames and a break only tells the product g·s(M(t)) at one instant; with a
#: 1 s ramp the zipper runs in stages over ~0.3 s (the stretch rises slowly, the front stalls between
#: columns), the stages sample the breaking threshold at different moistures, and the glue strength
#: and the evaporation rate can be told apart (measured: the Gauss–Newton correlation of the two
#: falls from 0.999 to the value in the closing note of the fitting issue).
OPENING_RISE = 1.0


def fit_scene(scenario: str, mesh, *, fps: float, dtype=jnp.float32, rise: float = OPENING_RISE,
              dt_max: float | None = None, **params) -> Scene:
    """The smooth (differentiable) scene a fit starts from: the ``scenario`` preset on ``mesh`` at
    ``fps`` with the fitting ramp ``rise``; ``params``: glue_strength, evaporation_rate, onset,
    muscle_gain, lambda_max overrides."""
    from jaxlips.scenarios import scenario_scene

    scene, _ = scenario_scene(scenario, mesh, fps=fps, dtype=dtype, dt_max=dt_max, hard=False, rise=rise, **params)
    return scene


#: Largest model (elements) whose Jacobian tangents are batched with ``vmap`` (all, as measured):
#: ``benchmarks/bench_fit.py --tangents`` (float32, 2-core CPU, 10 frames at 60 fps, Δt 2e-5): coarse
#: mouth (284 elements) one tangent alone ~8x a forward run, vmap over 4 tangents 6.2x in all; paper
#: mouth (3,342 elements) vmap over 3 tangents 4.57x, lax.map one after the other 26.7x. (On the big
#: TLED benchmark models without saliva vmap had been the slower one, 13x.)
VMAP_MAX_ELEMENTS = 10**9


#: What the analysis loses of an opening, in pixels of its work image (area: per unit of opening
#: width), measured by ``benchmarks/calibrate_soft_metrics.py`` over 98 frames of smooth renders
#: (coarse mesh, 240 and 480 px mouths, single/double/non-sticky, h_vis = 0.5 mm): medians
#: (quartiles) area −0.99 (−1.05/−0.89) px, width −0.88 (−2.17/−0.09) px, height −0.95 (−1.39/−0.69) px.
MEASUREMENT_INSET_PX = {"area": 0.99, "width": 0.88, "height": 0.95}


def measured(curves: Array, work_width: float) -> Array:
    """The measurement model: soft curves (3, F) (area, width, height) → what the analysis would
    measure at ``work_width`` px (see the module docstring)."""
    area, width, height = curves
    px = 1.0 / work_width

    def shrink(x, d):
        return x - d * (1.0 - jnp.exp(-x / d))

    return jnp.stack([
        shrink(area, MEASUREMENT_INSET_PX["area"] * px * jnp.maximum(width, 1e-3)),
        shrink(width, MEASUREMENT_INSET_PX["width"] * px),
        shrink(height, MEASUREMENT_INSET_PX["height"] * px),
    ])


class FitProblem(eqx.Module):
    """Everything a residual evaluation needs.

    Attributes:
        scene: the scene at the base parameter values (its glue field gives the pattern).
        outline: the mouth outline of the scene's mesh (for the soft metrics).
        t: (T,) target times (s). target: (3, T) target curves. scale: (3,) weights / metric scales.
        names: the fitted parameters, in order. glue_ref: the glue strength the scene's field has
            at ``glue_scale = 1`` (the fitted glue strength rescales the whole field).
        n_frames: frames simulated (covering the last target time).
        tau, visible_gap: soft-metric settings (see :func:`jaxlips.render.profile_metrics`).
        tangents: how the Jacobian's P tangents go through the simulation: ``"vmap"`` (all at once)
            or ``"map"`` (one after the other). See :data:`VMAP_MAX_ELEMENTS`.
        work_width: the target's analysis work width (px) for the measurement model; None: compare
            the soft metrics as they are.
    """

    scene: Scene
    outline: MouthOutline
    t: Array
    target: Array
    scale: Array
    names: tuple[str, ...] = eqx.field(static=True)
    glue_ref: float = eqx.field(static=True)
    n_frames: int = eqx.field(static=True)
    tau: float = eqx.field(static=True, default=1e-4)
    visible_gap: float = eqx.field(static=True, default=VISIBLE_GAP)
    tangents: str = eqx.field(static=True, default="vmap")
    work_width: float | None = eqx.field(static=True, default=None)

    @property
    def num_residuals(self) -> int:
        return int(self.target.size)


def make_problem(
    scene: Scene,
    mesh,
    target: Target,
    names: Sequence[str] = ("glue_strength", "evaporation_rate", "onset", "muscle_gain"),
    *,
    glue_ref: float = 0.08,
    weights: Sequence[float] = (1.0, 1.0, 1.0),
    tau: float = 1e-4,
    visible_gap: float = VISIBLE_GAP,
    tangents: str = "auto",
    measurement: bool = True,
) -> FitProblem:
    """Set up a fit of ``names`` so that ``scene`` (built on ``mesh``) matches ``target``.

    ``measurement``: pass the simulated curves through the analysis' measurement model (module doc)."""
    names = tuple(names)
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown:
        raise FitError(f"unknown parameter(s) {unknown}: choose from {', '.join(PARAMETERS)}")
    if len(set(names)) != len(names) or not names:
        raise FitError(f"parameters must be distinct and at least one: {names}")
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (3,) or np.any(w < 0) or not np.any(w > 0):
        raise FitError(f"weights must be 3 non-negative numbers (area, width, height), got {weights}")
    if tangents == "auto":
        tangents = "vmap" if scene.model.num_elements <= VMAP_MAX_ELEMENTS else "map"
    if tangents not in ("vmap", "map"):
        raise FitError(f"tangents must be 'auto', 'vmap' or 'map', got {tangents!r}")
    n_frames = max(2, math.ceil(target.duration * scene.fps - 1e-9))
    dtype = scene.dtype
    return FitProblem(
        scene=scene,
        outline=MouthOutline.of(mesh),
        t=jnp.asarray(target.t, dtype),
        target=jnp.asarray(target.values, dtype),
        scale=jnp.asarray(w / target.scales(), dtype),
        names=names,
        glue_ref=float(glue_ref),
        n_frames=int(n_frames),
        tau=float(tau),
        visible_gap=float(visible_gap),
        tangents=tangents,
        work_width=float(target.work_width) if measurement else None,
    )


def to_theta(problem: FitProblem, values: dict[str, float]) -> Array:
    """Natural parameter values → the unconstrained vector θ (log for positive parameters)."""
    out = []
    for n in problem.names:
        if n not in values:
            raise FitError(f"no start value for {n}")
        v = float(values[n])
        if not math.isfinite(v):
            raise FitError(f"the start value of {n} must be finite, got {v}")
        if PARAMETERS[n].log:
            if not v > 0:
                raise FitError(f"{n} must be positive to be fitted in log space, got {v}")
            v = math.log(v)
        out.append(v)
    return jnp.asarray(out, problem.scene.dtype)


def from_theta(problem: FitProblem, theta: Array) -> dict[str, Array]:
    """θ → natural parameter values (traceable)."""
    return {n: (jnp.exp(theta[i]) if PARAMETERS[n].log else theta[i]) for i, n in enumerate(problem.names)}


#: Start values of log-fitted parameters whose scene value is not positive (the presets have no
#: evaporation): 100 /s, moisture gone from the paper's M0 = 100 in 1 s (the TaL clip fitted ~180 /s).
DEFAULT_START = {"evaporation_rate": 100.0}


def start_values(problem: FitProblem) -> dict[str, float]:
    """The start of a fit when none is given: the scene's values, with :data:`DEFAULT_START` for a
    log-fitted parameter that is not positive in the scene."""
    out = current_values(problem)
    for n, v in out.items():
        if PARAMETERS[n].log and not v > 0:
            out[n] = DEFAULT_START[n]
    return out


def current_values(problem: FitProblem) -> dict[str, float]:
    """The parameter values the problem's scene has now."""
    s = problem.scene
    now = {
        "glue_strength": float(s.glue_scale) * problem.glue_ref,
        "evaporation_rate": float(s.moisture.evaporation_rate),
        "onset": float(s.muscles.onset),
        "muscle_gain": float(s.muscles.gain),
        "lambda_max": float(s.lambda_max),
    }
    return {n: now[n] for n in problem.names}


def scene_at(problem: FitProblem, theta: Array) -> Scene:
    """The scene with the parameters θ."""
    kw = dict(from_theta(problem, theta))
    if "glue_strength" in kw:  # the fitted strength rescales the scene's whole glue field
        kw["glue_scale"] = kw.pop("glue_strength") / problem.glue_ref
    return problem.scene.with_params(**kw)


def simulated_curves(problem: FitProblem, theta: Array) -> tuple[Array, Array]:
    """Simulate at θ: times (F+1,) from 0 and the soft metric curves (3, F+1) (area, width, height)."""
    scene = scene_at(problem, theta)
    traj = simulate(scene, n_frames=problem.n_frames, check_finite=False)
    positions = traj.nodes[None] + traj.u

    def metrics(p, d):
        m = profile_metrics(problem.outline, p, d, tau=problem.tau, visible_gap=problem.visible_gap)
        return jnp.stack([m[k] for k in FITTED_METRICS])

    curves = jax.vmap(metrics)(positions, traj.damage).T  # (3, F)
    if problem.work_width is not None:
        curves = measured(curves, problem.work_width)
    curves = jnp.concatenate([jnp.zeros((3, 1), curves.dtype), curves], axis=1)
    times = jnp.concatenate([jnp.zeros(1, traj.time.dtype), traj.time])
    return times, curves


def residuals(theta: Array, problem: FitProblem) -> Array:
    """The (3T,) weighted residual vector at θ (see the module docstring)."""
    times, curves = simulated_curves(problem, theta)
    sim = jax.vmap(lambda c: jnp.interp(problem.t, times, c))(curves)  # (3, T)
    # in θ's dtype: a float32 problem stays float32 when x64 is on (optimistix needs one structure)
    return ((sim - problem.target) * problem.scale[:, None]).reshape(-1).astype(theta.dtype)


def residual_function(
    *, on_residual: Callable[[], None] | None = None, on_jacobian: Callable[[], None] | None = None
) -> Callable[[Array, FitProblem], Array]:
    """``fn(theta, problem) -> residuals`` for optimistix, with the streaming forward-mode Jacobian.

    ``on_residual`` / ``on_jacobian`` are called (on the host) each time a residual vector or a
    Jacobian is evaluated, to count simulations. Only θ is differentiated.
    """

    @jax.custom_jvp
    def fn(theta, problem):
        if on_residual is not None:
            jax.debug.callback(on_residual)
        return residuals(theta, problem)

    @fn.defjvp
    def fn_jvp(primals, tangents):
        theta, problem = primals
        dtheta = tangents[0]
        if on_jacobian is not None:
            jax.debug.callback(on_jacobian)
        ys, jac = _jacobian(problem, theta)
        return ys, jac @ dtheta

    return fn


def _jacobian(problem: FitProblem, theta: Array) -> tuple[Array, Array]:
    """Residuals (3T,) and their Jacobian (3T, P) by forward mode, tangents as ``problem.tangents``."""
    basis = jnp.eye(theta.shape[0], dtype=theta.dtype)
    push = lambda v: jax.jvp(lambda th: residuals(th, problem), (theta,), (v,))  # noqa: E731
    if theta.shape[0] == 1:
        # one tangent: a plain JVP. vmap over a batch of one is 7x slower on XLA CPU (coarse mouth,
        # float32, 30 frames: 17.5 s against 2.4 s for the plain JVP and 1.0 s for the residuals alone)
        ys, jac_t = push(basis[0])
        return ys, jac_t[:, None]
    if problem.tangents == "vmap":
        ys, jac_t = jax.vmap(push)(basis)
    else:
        ys, jac_t = jax.lax.map(push, basis)
    return ys[0], jac_t.T


def jacobian(problem: FitProblem, theta: Array) -> Array:
    """(3T, P) Jacobian of the residuals w.r.t. θ, by forward mode."""
    return _jacobian(problem, theta)[1]
