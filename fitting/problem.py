"""The fit's problem: simulated soft metric curves minus a video's curves, on the video's times.

The unknowns are a :class:`~jaxlips.lips.parameters.LipParameters` pytree with the fitted fields set,
in the unconstrained space of :meth:`~jaxlips.lips.parameters.LipParameters.unconstrained` (log of
the positive parameters: glue strength, evaporation rate, muscle gain; the onset time as itself).
:func:`residuals` maps them back (``constrained``) and onto the scene
(:meth:`~jaxlips.lips.scene.Scene.with_parameters`), under the same names all the way. Nuisance
parameters, and why:

* ``onset`` (s) — when the muscles start pulling, on the clip's clock (0 at its first frame). A video does not
  start at the instant the mouth starts to open, and without a time shift no parameter of the
  saliva can match the curves' timing.
* ``muscle_gain`` — the muscles' strength (m/s², force per unit nodal mass). A real mouth opens wider
  or narrower, faster or slower than our default; the final height is set by the pull, not by the
  glue, so it must be free for the glue to be judged on the *shape* of the opening (zipper vs all at
  once).

Residual vector: for each metric m in (area, width, height), (sim_m(t_k) − video_m(t_k)) · w_m / s_m
stacked over the T video frames, where s_m is the largest value of the video's curve and w_m a user
weight (default 1). The simulated curves go through the measurement model (:mod:`fitting.measurement`).
With a ``count_weight`` κ > 0, T rows κ·(soft count(t_k) − the video's count at t_k) follow (the smooth
number of openings, :func:`~jaxlips.render.profile.profile_metrics`' ``soft_count``: for a double
opening, two and then one at the merge, the signal that says where the lips stick; :data:`COUNT_WEIGHT`).
Then the priors of fitted array parameters, as rows: the activation's roughness and the glue
profile's roughness and gauge (:func:`~jaxlips.lips.glue_profile.profile_penalty`).
The simulation keeps one state per video-rate frame of the scene (``scene.fps``); its curves, with the
closed mouth at the simulation's start prepended, are interpolated linearly to the video's times.

Time: everything is on the clip's clock (0 at its first frame). The simulation starts at rest at
``origin`` (``scene.time_origin``, at or before the target's first frame, before 0 when the muscles
pulled before the clip starts), and the moisture there is M₀ − φ·origin: a window late in a clip is fitted with the moisture of its time, and the
muscles' ``onset`` is a clip time.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from jaxlips.lips.constants import GLUE_STRENGTH, VISIBLE_GAP
from jaxlips.lips.activation import second_differences
from jaxlips.lips.glue_profile import PROFILE_SMOOTHNESS, profile_penalty, profile_penalty_rows
from jaxlips.lips.parameters import PARAMETER_INFO, LipParameters, base_name
from jaxlips.lips.presets import SCENARIOS, scenario_scene
from jaxlips.lips.scene import Scene
from jaxlips.lips.simulate import simulate
from jaxlips.render.outline import MouthOutline
from jaxlips.render.profile import profile_metrics

from .errors import FitError
from .measurement import measured
from .target import FITTED_METRICS, Target

__all__ = [
    "OPENING_RISE",
    "DEFAULT_NAMES",
    "VIDEO_NAMES",
    "DEFAULT_START",
    "fit_scene",
    "FitProblem",
    "make_problem",
    "unknowns",
    "values_of",
    "start_values",
    "loss",
    "fitted_scene",
    "simulated_curves",
    "residuals",
    "curve_residuals",
    "COUNT_WEIGHT",
]

#: κ of the count rows when a fit uses them (the glue profile's fits): one opening too many or too few
#: on a frame weighs as much as a 25 % misfit of one metric there.
COUNT_WEIGHT = 0.25

#: Muscle activation ramp (s) of the fitted scenes. The presets ramp in 0.25 s, so the lips tear open
#: within two or three frames and a break only tells the product g·s(M(t)) at one instant; with a
#: 1 s ramp the zipper runs in stages over ~0.3 s (the stretch rises slowly, the front stalls between
#: columns), the stages sample the breaking threshold at different moistures, and the glue strength
#: and the evaporation rate can be told apart. ``jaxlips simulate --rise 1`` renders a preset with it.
OPENING_RISE = 1.0
#: What a fit of a real video fits by default: the two saliva parameters and two nuisances.
DEFAULT_NAMES = ("glue_strength", "evaporation_rate", "onset", "muscle_gain")
#: What :func:`fitting.fit_clip` fits on a video by default: those and the activation ramp's duration
#: ``rise`` (from the presets' 0.25 s), a nuisance as the onset and the gain are.
VIDEO_NAMES = DEFAULT_NAMES + ("rise",)
#: Start values of positive parameters whose scene value is not positive (the presets have no
#: evaporation): 100 /s, moisture gone from the paper's M0 = 100 in 1 s (the TaL clip fitted ~180 /s);
#: the paper's glue strength (the ``nonsticky`` preset has none: fitted there, it starts at this).
DEFAULT_START = {"evaporation_rate": 100.0, "glue_strength": GLUE_STRENGTH}


def fit_scene(scenario: str, mesh, *, fps: float, dtype=jnp.float32, rise: float = OPENING_RISE,
              dt_max: float | None = None, activation=None, glue_profile=None, event: bool = False,
              **params) -> Scene:
    """The smooth (differentiable) scene a fit starts from: the ``scenario`` preset on ``mesh`` at
    ``fps`` with the fitting ramp ``rise``, or ``activation`` rows (times, values) — not the preset's
    own time course (``double``'s two stages, ``speech``'s syllables are forward animations; a fit
    assumes one ramp with its onset and gain as nuisances, or fits a(t) itself); ``glue_profile``: (x, g)
    rows of the glue along the mouth line instead of the preset's; ``event``: the saliva breaks by the
    hard switch with its break instants' derivatives (:func:`~jaxlips.lips.saliva.event_damage_update`:
    the curves of the presets' hard switch; what :func:`fitting.fit_clip` fits a video with), False: the
    smooth damage of temperature τ (the synthetic demo's; with it a fit of a hard-switch video from
    ``jaxlips simulate`` stopped 0.9 in loss from the truth); ``params``: values of
    :class:`LipParameters` fields (:meth:`~jaxlips.lips.scene.Scene.with_parameters`)."""
    if activation is None and isinstance(scenario, str) and scenario in SCENARIOS:
        scenario = dataclasses.replace(SCENARIOS[scenario], activation=None)
    scene, _ = scenario_scene(scenario, mesh, fps=fps, dtype=dtype, dt_max=dt_max, hard=False, rise=rise,
                              activation=activation, glue_profile=glue_profile, event=event)
    return scene.with_parameters(**params) if params else scene


class FitProblem(eqx.Module):
    """Everything a residual evaluation needs.

    Attributes:
        scene: the scene at the base parameter values (it carries its mesh and glue pattern).
        outline: the mouth outline of the scene's mesh (for the soft metrics).
        t: (T,) target times (s). target: (3, T) target curves. scale: (3,) weights / metric scales.
        names: the fitted parameters, in :class:`LipParameters` order.
        n_frames: frames simulated from ``scene.time_origin`` (covering the last target time).
        tau, visible_gap: soft-metric settings (see :func:`jaxlips.render.profile.profile_metrics`).
        work_width: () the target's analysis work width (px) for the measurement model; None: compare
            the soft metrics as they are. insets: (3,) the measurement model's insets (work px) for the
            target's method and mouth size (:func:`fitting.measurement.inset_px`). gate: (2,) its slit
            gate (H₀, S) in work px (:func:`fitting.measurement.gate_px`).
        blur: σ (frames) of the coarse stage's smoothing (0: none). smoothness: ω of the activation's
            roughness rows. count_weight: κ of the count rows (0: none). count: (T,) the target's
            number of openings per frame. profile_smoothness: ω of the glue profile's roughness rows.
    """

    scene: Scene
    outline: MouthOutline
    t: Array
    target: Array
    scale: Array
    names: tuple[str, ...] = eqx.field(static=True)
    n_frames: int = eqx.field(static=True)
    tau: float = eqx.field(static=True, default=1e-4)
    visible_gap: float = eqx.field(static=True, default=VISIBLE_GAP)
    work_width: Array | None = None
    insets: Array | None = None
    gate: Array | None = None
    blur: Array | float = 0.0
    smoothness: float = eqx.field(static=True, default=0.0)
    count_weight: float = eqx.field(static=True, default=0.0)
    count: Array | None = None
    profile_smoothness: float = eqx.field(static=True, default=PROFILE_SMOOTHNESS)

    @property
    def num_activation_rows(self) -> int:
        """Rows of the activation's smoothness penalty (0 if not fitted)."""
        if "activation" not in self.names or self.smoothness <= 0:
            return 0
        return int(self.scene.muscles.curve.values.shape[0]) - 2

    @property
    def num_profile_rows(self) -> int:
        """Rows of the glue profile's prior (roughness and gauge; 0 if not fitted)."""
        if "glue_profile" not in self.names:
            return 0
        return profile_penalty_rows(int(self.scene.glue_profile.coefficients.shape[0]))

    @property
    def num_penalty_rows(self) -> int:
        """Rows of the priors at the end of the residuals (the activation's, then the profile's)."""
        return self.num_activation_rows + self.num_profile_rows

    @property
    def num_blocks(self) -> int:
        """Data blocks of T rows before the priors: the 3 metrics, and the count when weighted."""
        return int(self.target.shape[0]) + (1 if self.count_weight > 0 else 0)

    @property
    def num_residuals(self) -> int:
        return self.num_blocks * int(self.target.shape[1]) + self.num_penalty_rows


def make_problem(
    scene: Scene,
    target: Target,
    names: Sequence[str] = DEFAULT_NAMES,
    *,
    weights: Sequence[float] = (1.0, 1.0, 1.0),
    tau: float = 1e-4,
    visible_gap: float = VISIBLE_GAP,
    measurement: bool = True,
    origin: float = 0.0,
    smoothness: float = 0.0,
    count_weight: float = 0.0,
    profile_smoothness: float = PROFILE_SMOOTHNESS,
    n_frames: int = 0,
) -> FitProblem:
    """Set up a fit of ``names`` (fields of :class:`LipParameters`) so that ``scene`` matches ``target``.

    ``measurement``: pass the simulated curves through the analysis' measurement model. ``origin``:
    the clip time (s) where the simulation starts at rest (at most the target's first frame time; it may
    be negative). ``smoothness``: the weight ω of the activation's roughness rows
    ω·(c_{k−1} − 2c_k + c_{k+1}) of its knot values, appended to the residuals when ``"activation"``
    is fitted (a scene with an activation curve; :func:`residuals`). ``count_weight``: κ of the count
    rows (0: none; :data:`COUNT_WEIGHT`). ``profile_smoothness``: ω of the glue profile's roughness
    rows when ``"glue_profile"`` is fitted (a scene with a profile: :meth:`Scene.with_glue_profile`).
    ``n_frames``: frames to simulate at the least (default: those that reach the last target frame);
    problems with the same number of target frames and of simulated frames share compiled programs
    (:func:`fitting.systematic.systematic_shifts` gives its renders' problems the fit's)."""
    names = tuple(names)
    unknown = [n for n in names if n not in PARAMETER_INFO]
    if unknown:
        raise FitError(f"unknown parameter(s) {unknown}: choose from {', '.join(PARAMETER_INFO)}")
    if len(set(names)) != len(names) or not names:
        raise FitError(f"parameters must be distinct and at least one: {names}")
    if "activation" in names and scene.muscles.curve is None:
        raise FitError("fitting the activation needs a scene with an activation curve (fitting.clip)")
    if "glue_profile" in names and scene.glue_profile is None:
        raise FitError("fitting the glue profile needs a scene with one (Scene.with_glue_profile)")
    for label, v in (("smoothness", smoothness), ("count_weight", count_weight),
                     ("profile_smoothness", profile_smoothness)):
        if not (math.isfinite(v) and v >= 0):
            raise FitError(f"{label} must be a non-negative number, got {v}")
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != (3,) or np.any(w < 0) or not np.any(w > 0):
        raise FitError(f"weights must be 3 non-negative numbers (area, width, height), got {weights}")
    origin = float(origin)
    if not origin <= target.start + 1e-9:
        raise FitError(f"the simulation must start at or before the first frame ({target.start:g} s), got {origin:g} s")
    n_frames = max(2, math.ceil((target.end - origin) * scene.fps - 1e-9), int(n_frames))
    dtype = scene.dtype
    return FitProblem(
        scene=scene.starting_at(origin),
        outline=MouthOutline.of(scene.mesh),
        t=jnp.asarray(target.t, dtype),
        target=jnp.asarray(target.values, dtype),
        scale=jnp.asarray(w / target.scales(), dtype),
        names=tuple(n for n in PARAMETER_INFO if n in names),
        n_frames=int(n_frames),
        tau=float(tau),
        visible_gap=float(visible_gap),
        # an array: clips analysed at other work widths share one compiled program (a corpus fit
        # compiles once, not once per clip)
        work_width=jnp.asarray(float(target.work_width), dtype) if measurement else None,
        insets=jnp.asarray(target.insets, dtype) if measurement else None,
        gate=jnp.asarray(target.gate, dtype) if measurement else None,
        smoothness=float(smoothness),
        blur=jnp.zeros((), dtype),  # an array: the coarse stage's σ is a value of the same program
        count_weight=float(count_weight),
        count=jnp.asarray(target.count, dtype) if count_weight > 0 else None,
        profile_smoothness=float(profile_smoothness),
    )


def _value_of(problem: FitProblem, values: dict, n: str) -> np.ndarray:
    """The natural value of ``n`` from ``values``: a scalar, or an array parameter given whole (``n``)
    or by element (``n[k]``), shaped as the scene holds it."""
    shape = np.shape(PARAMETER_INFO[n].where(problem.scene))
    if n in values:
        v = np.asarray(values[n], np.float64)
        if shape and v.shape != shape:
            raise FitError(f"{n} must have shape {shape}, got {v.shape}")
        return v
    if shape:
        keys = [f"{n}[{k}]" for k in range(int(np.prod(shape)))]
        if all(k in values for k in keys):
            return np.array([float(values[k]) for k in keys]).reshape(shape)
    raise FitError(f"no start value for {n}")


def unknowns(problem: FitProblem, values: dict[str, float], dtype=None) -> LipParameters:
    """Natural parameter values → the unknowns (a LipParameters in the unconstrained space). An array
    parameter (the activation's knots) is given whole or as ``name[k]`` entries."""
    out = {}
    for n in problem.names:
        v = _value_of(problem, values, n)
        if not np.all(np.isfinite(v)):
            raise FitError(f"the start value of {n} must be finite, got {v}")
        if PARAMETER_INFO[n].positive and not np.all(v > 0):
            raise FitError(f"{n} must be positive to be fitted in log space, got {v}")
        out[n] = jnp.asarray(v, dtype or problem.scene.dtype)
    return LipParameters(**out).unconstrained()


def values_of(y: LipParameters) -> dict[str, float]:
    """The unknowns → natural parameter values as Python floats."""
    return y.constrained().values()


def start_values(problem: FitProblem) -> dict[str, float]:
    """The start of a fit when none is given: the scene's values, with :data:`DEFAULT_START` for a
    positive parameter that is not positive in the scene."""
    out = problem.scene.parameters(problem.names).values()
    for n, v in out.items():
        if PARAMETER_INFO[base_name(n)].positive and not v > 0:
            out[n] = DEFAULT_START[n]
    return out


def fitted_scene(problem: FitProblem, y: LipParameters) -> Scene:
    """The scene at the unknowns ``y``."""
    return problem.scene.with_parameters(y.constrained())


@functools.partial(jax.jit, static_argnames="count")
def simulated_curves(problem: FitProblem, y: LipParameters, *, count: bool = False) -> tuple[Array, Array]:
    """Simulate at ``y``: times (F+1,) from the origin and the soft metric curves (3, F+1) (area, width,
    height); with ``count`` a fourth row, the smooth count of openings (not through the measurement
    model: a count is a count). Compiled as one program (called alone, the metrics' small operations
    would each compile on their own: ~250 compilations, 9 s, in one fit command)."""
    traj = simulate(fitted_scene(problem, y), n_frames=problem.n_frames, check_finite=False)
    keys = FITTED_METRICS + (("soft_count",) if count else ())

    def metrics(p, d):
        m = profile_metrics(problem.outline, p, d, tau=problem.tau, visible_gap=problem.visible_gap)
        return jnp.stack([m[k] for k in keys])

    curves = jax.vmap(metrics)(traj.positions(), traj.damage).T  # (3 or 4, F)
    if problem.work_width is not None:
        curves = curves.at[:3].set(measured(curves[:3], problem.work_width, problem.insets, problem.gate))
    curves = jnp.concatenate([jnp.zeros((len(keys), 1), curves.dtype), curves], axis=1)
    times = jnp.concatenate([jnp.reshape(traj.origin, (1,)).astype(traj.time.dtype), traj.time])
    return times, curves


def blur_matrix(n: int, sigma, dtype=jnp.float32) -> Array:
    """(n, n) row-normalised Gaussian smoothing over frames (σ in frames, traceable; rows renormalised at
    the ends, so a constant stays constant); σ = 0 is the identity."""
    i = jnp.arange(n, dtype=dtype)
    s = jnp.maximum(jnp.asarray(sigma, dtype), 1e-3)  # below 1e-3 frames: exactly the identity
    w = jnp.exp(-0.5 * ((i[:, None] - i[None]) / s) ** 2)
    return w / jnp.sum(w, axis=1, keepdims=True)


def residuals(y: LipParameters, problem: FitProblem) -> Array:
    """The (3T,) weighted residual vector at the unknowns ``y`` (see the module docstring), followed
    by the activation's ``smoothness`` rows when it is fitted (:attr:`FitProblem.num_penalty_rows`); with
    ``problem.blur`` σ > 0 frames, the simulated and target curves are both smoothed over time first
    (:func:`blur_matrix`: the coarse stage of :func:`fitting.orchestrate.fit`).

    Called as it is, it runs two compiled programs: the simulation (:func:`simulated_curves`, the
    program every other caller of it shares: the fitted and start curves, a window's probe) and the
    comparison (:func:`curve_residuals`); under a transformation (the Jacobian's JVPs, a vmap) both are
    traced into the caller's program. Compiling ``jax.jit(residuals)`` instead would compile the
    simulation a second time (measured: 7–9 s on the coarse mouth), once per problem structure."""
    return curve_residuals(y, problem, *simulated_curves(problem, y, count=problem.count_weight > 0))


def loss(y: LipParameters, problem: FitProblem) -> float:
    """0.5 Σ r² of :func:`residuals` at ``y``, in float64; inf where a residual is not finite."""
    r = np.asarray(residuals(y, problem), dtype=np.float64)
    return 0.5 * float(np.sum(r**2)) if np.all(np.isfinite(r)) else np.inf


@jax.jit
def curve_residuals(y: LipParameters, problem: FitProblem, times: Array, curves: Array) -> Array:
    """:func:`residuals` from the simulated curves (:func:`simulated_curves` at ``y`` with the count row
    when ``problem.count_weight`` > 0): the comparison with the target and the priors' rows."""
    counted = problem.count_weight > 0
    sim = jax.vmap(lambda c: jnp.interp(problem.t, times, c))(curves)  # (3 or 4, T)
    diff = (sim[:3] - problem.target) * problem.scale[:, None]
    if counted:
        diff = jnp.concatenate([diff, (problem.count_weight * (sim[3] - problem.count))[None]])
    # traced, not static: the coarse stage (σ > 0) and the fine one (σ = 0: the identity) share one
    # compiled program
    diff = diff @ blur_matrix(diff.shape[1], problem.blur, diff.dtype).T
    dtype = jax.tree_util.tree_leaves(y)[0].dtype
    # in the unknowns' dtype: a float32 problem stays float32 when x64 is on (optimistix needs one structure)
    out = [diff.reshape(-1).astype(dtype)]
    if problem.num_activation_rows:
        out.append((problem.smoothness * second_differences(y.activation)).astype(dtype))
    if problem.num_profile_rows:
        out.append(profile_penalty(y.glue_profile, problem.profile_smoothness).astype(dtype))
    return jnp.concatenate(out)
