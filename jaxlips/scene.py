"""The sticky-lip scene: tissue + breaking saliva + moisture + muscles, and its simulation.

A :class:`Scene` bundles the TLED model of a :class:`~jaxlips.mesh.LipMesh` (tissue: neo-Hookean
μ = 800 Pa, K = 7000 Pa, ρ = 1050 kg/m³; saliva: μ = 7700 Pa, K = 191000 Pa, ρ = 1050 kg/m³;
mass damping 80 1/s; hourglass κ = 0.075; posterior surface and outer border fixed, no gravity),
the saliva layer (element ids, reference normals, glue field), the moisture model, the muscles and
the damage temperature. :func:`simulate` runs it and keeps one state per video frame.

Time step rule: the frame period 1/fps must be a whole number of steps, so
``steps_per_frame = ceil((1/fps) / dt_max)`` and ``dt = (1/fps) / steps_per_frame`` — the largest
step ≤ ``dt_max`` (default 1e-5 s, the paper's) dividing the frame period. At 60 fps: 1667 steps per
frame, Δt = 9.998e-6 s.

Fitted parameters are array leaves: ``glue_scale`` (multiplies the glue field), ``lambda_max``,
``moisture.evaporation_rate``, ``moisture.initial``, ``muscles.gain``, ``muscles.onset``, ``tau``.
Forward-mode derivatives (``jax.jvp`` of a closure that ``eqx.tree_at``'s them in) cost a constant
multiple of a run with memory flat in the number of steps.

Calibration (measured on this CPU, float32, 60 fps): muscle gain 80 m/s² (default set, see
:mod:`jaxlips.muscles`) opens the ``nonsticky`` mouth to 0.265 of its width by 0.3 s on the coarse
mesh and 0.291 at paper resolution (plateau from ~0.25 s, the end of the activation ramp).
λ_max = 1.8, so the paper's glue 0.08 breaks at λ_c = 1.064 and the central 0.18 at 1.144 (the
saliva, K = 191 kPa, is much stiffer than the tissue: an intact layer stretches only ~10–15 % under the
full muscle pull, an isolated central bridge ~16 %). Damage temperature τ = 0.03 (stretch units) with
the zero-at-rest sigmoid of :func:`jaxlips.saliva.damage_update`: the smallest τ at which forward-mode
derivatives through the breaking agree with central differences to ≤ 1e-4 on the coarse mesh (τ = 0.01
gave 6e-4 at the best FD step, τ = 0.002 did not converge). The smooth damage at this τ starts
softening the layer well before λ_c, which blurs the double-opening behaviour, so the presets
(:mod:`jaxlips.scenarios`) use the hard switch for forward animations. Hard switch, coarse mesh:
``single`` opens at the centre at frame 8 and zips out to the last glued columns by frame 11;
``double`` shows two openings at frames 10–11 and one from frame 12 (the paper: ~45 — our central
bridge breaks much earlier, since the muscle activation is complete at 0.25 s).

Order within one step n (t = nΔt): internal force with the saliva scaled by (1 − d_{n−1});
central-difference update; then the damage is updated from the stretch at u_n: d_n =
max(d_{n−1}, σ((λ(u_n) − λ_c(t_n))/τ)). (The damage acts on the force one step later.)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from .errors import SimulationError
from .mesh import SALIVA, LipMesh, mouth_mesh
from .moisture import Moisture
from .muscles import DEFAULT_MUSCLE_GAIN, DEFAULT_ONSET, DEFAULT_RISE, MuscleSet, default_muscles
from .saliva import (
    DEFAULT_TAU,
    SALIVA_BULK,
    SALIVA_DENSITY,
    SALIVA_MU,
    break_threshold,
    damage_update,
    glue_field,
    layer_stretch,
)
from .tled import BoundaryConditions, TLEDModel, _central_difference_coefficients, _internal_force_k, _Kernel
from .tled import lumped_mass, make_model

__all__ = [
    "Scene",
    "SceneTrajectory",
    "make_scene",
    "simulate",
    "frame_time_step",
    "contour_gap",
    "TISSUE_MU",
    "TISSUE_BULK",
    "TISSUE_DENSITY",
    "DAMPING",
    "DEFAULT_LAMBDA_MAX",
    "DEFAULT_DT",
    "OPEN_THRESHOLD",
    "open_segments",
    "count_openings",
]

TISSUE_MU = 800.0
TISSUE_BULK = 7000.0
TISSUE_DENSITY = 1050.0
DAMPING = 80.0
HG_KAPPA = 0.075
DEFAULT_DT = 1e-5
#: λ_max: λ_c = 1 + (λ_max − 1) g s. Calibrated so that the paper's glue values give its behaviour.
DEFAULT_LAMBDA_MAX = 1.8
#: A contour column is "open" where the opening (gap − rest gap) exceeds this (m).
OPEN_THRESHOLD = 5e-4


def frame_time_step(fps: float, dt_max: float = DEFAULT_DT) -> tuple[float, int]:
    """(dt, steps_per_frame): the largest step ≤ dt_max that divides the frame period 1/fps."""
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be positive, got {fps}")
    if not (dt_max > 0 and math.isfinite(dt_max)):
        raise ValueError(f"dt_max must be positive, got {dt_max}")
    period = 1.0 / fps
    n = max(1, math.ceil(period / dt_max * (1 - 1e-12)))
    return period / n, n


class Scene(eqx.Module):
    """A sticky-lip scene (see the module doc). Build it with :func:`make_scene`.

    Attributes (S saliva elements, C contour columns):
        model: the TLED model (materials per element, fixed nodes as prescribed zero displacement);
            its elements are the mesh's tissue elements followed by its saliva elements, in the
            order of ``saliva_elements``.
        saliva_elements: (S,) element ids in the mesh. saliva_normal: (S, 3) reference layer normals.
        saliva_position: (S,) x / (mouth_width/2) of each saliva element.
        glue: (S,) glue field g. glue_scale: scalar factor on it (fit). lambda_max: λ_max (fit).
        moisture: :class:`~jaxlips.moisture.Moisture`. muscles: :class:`~jaxlips.muscles.MuscleSet`.
        tau: damage temperature τ. initial_damage: (S,) damage at t = 0.
        upper_contour, lower_contour: (C,) front-edge node ids (left → right).
        corners: (2, 3), mouth_width: natural mouth width (m).
        fps, steps_per_frame: video rate and steps per frame (dt = model.dt).
        hard: zero-temperature (hard switch) damage and exact moisture clamp.
    """

    model: TLEDModel
    saliva_elements: Array
    saliva_normal: Array
    saliva_position: Array
    saliva_column: Array
    glue: Array
    glue_scale: Array
    lambda_max: Array
    moisture: Moisture
    muscles: MuscleSet
    tau: Array
    initial_damage: Array
    upper_contour: Array
    lower_contour: Array
    corners: Array
    mouth_width: float = eqx.field(static=True)
    fps: float = eqx.field(static=True)
    steps_per_frame: int = eqx.field(static=True)
    hard: bool = eqx.field(static=True, default=False)

    @property
    def dt(self) -> float:
        return self.model.dt

    @property
    def dtype(self):
        return self.model.dtype

    def with_params(self, **kw) -> "Scene":
        """Replace fitted parameters by name: glue_scale, lambda_max, tau, evaporation_rate,
        initial_moisture, muscle_gain, onset."""
        where = {
            "glue_scale": lambda s: s.glue_scale,
            "lambda_max": lambda s: s.lambda_max,
            "tau": lambda s: s.tau,
            "evaporation_rate": lambda s: s.moisture.evaporation_rate,
            "initial_moisture": lambda s: s.moisture.initial,
            "muscle_gain": lambda s: s.muscles.gain,
            "onset": lambda s: s.muscles.onset,
        }
        out = self
        for k, v in kw.items():
            if k not in where:
                raise ValueError(f"unknown parameter {k!r}: use one of {', '.join(where)}")
            old = where[k](out)
            out = eqx.tree_at(where[k], out, jnp.broadcast_to(jnp.asarray(v, self.dtype), jnp.shape(old)))
        return out


def make_scene(
    mesh: LipMesh | str = "paper",
    *,
    glue=0.08,
    glue_scale: float = 1.0,
    lambda_max: float = DEFAULT_LAMBDA_MAX,
    initial_moisture: ArrayLike = 100.0,
    critical_moisture: float = 100.0,
    evaporation_rate: ArrayLike = 0.0,
    moisture_width: float | None = None,
    muscles: MuscleSet | None = None,
    muscle_gain: float = DEFAULT_MUSCLE_GAIN,
    onset: float = DEFAULT_ONSET,
    rise: float = DEFAULT_RISE,
    tau: float = DEFAULT_TAU,
    hard: bool = False,
    broken: bool = False,
    fps: float = 60.0,
    dt_max: float = DEFAULT_DT,
    damping: float = DAMPING,
    dtype=jnp.float32,
) -> Scene:
    """Build a :class:`Scene`.

    Args:
        mesh: a LipMesh or a resolution name for :func:`~jaxlips.mesh.mouth_mesh`.
        glue: per-saliva-element glue strengths: a number (uniform), ``"uniform"`` (0.08),
            ``"central"`` (0.08 with 0.18 on the central elements) or an (S,) array.
        glue_scale, lambda_max: see the module doc. tau: damage temperature (τ = 0 → ``hard``).
        initial_moisture, critical_moisture, evaporation_rate, moisture_width: :class:`Moisture`.
        muscles: a MuscleSet (default :func:`~jaxlips.muscles.default_muscles` with
            ``muscle_gain``, ``onset``, ``rise``).
        hard: hard-switch damage and exact moisture clamp (forward runs).
        broken: start with the whole layer broken (no stickiness at all: the ``nonsticky`` preset).
        fps, dt_max: video rate and the largest allowed time step (see :func:`frame_time_step`).
    """
    if isinstance(mesh, str):
        mesh = mouth_mesh(mesh)
    if float(lambda_max) < 1:
        raise ValueError(f"lambda_max must be >= 1, got {lambda_max}")
    if float(tau) < 0:
        raise ValueError(f"tau must be >= 0, got {tau}")
    hard = bool(hard or float(tau) == 0.0)
    dt, spf = frame_time_step(fps, dt_max)
    region = np.asarray(mesh.region)
    sal = region == SALIVA
    mu = np.where(sal, SALIVA_MU, TISSUE_MU)
    bulk = np.where(sal, SALIVA_BULK, TISSUE_BULK)
    rho = np.where(sal, SALIVA_DENSITY, TISSUE_DENSITY)
    bcs = BoundaryConditions.free(mesh.num_nodes)
    prescribed = np.zeros((3, mesh.num_nodes), bool)
    prescribed[:, mesh.fixed_nodes] = True
    bcs = eqx.tree_at(lambda b: b.prescribed, bcs, prescribed)
    # The model holds the tissue elements first and the saliva elements last, in the order of
    # mesh.saliva_elements, so the step reads the saliva's F and applies its damage through static
    # slices instead of a gather and a scatter (measured on the paper mesh: 543 -> 461 µs per step).
    tissue = np.flatnonzero(~sal)
    order = np.concatenate([tissue, np.asarray(mesh.saliva_elements)])
    model = make_model(
        mesh.nodes, mesh.elements[order], mu=mu[order], bulk=bulk[order], density=rho[order], dt=dt,
        damping=damping, hg_kappa=HG_KAPPA, bcs=bcs, dtype=dtype,
    )
    f = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    if muscles is None:
        muscles = default_muscles(mesh, gain=muscle_gain, onset=onset, rise=rise, dtype=dtype)
    n_s = len(mesh.saliva_elements)
    return Scene(
        model=model,
        saliva_elements=jnp.asarray(mesh.saliva_elements, jnp.int32),
        saliva_normal=f(mesh.saliva_normal),
        saliva_position=f(mesh.saliva_position),
        saliva_column=jnp.asarray(mesh.saliva_column, jnp.int32),
        glue=f(glue_field(mesh, glue)),
        glue_scale=f(glue_scale),
        lambda_max=f(lambda_max),
        moisture=Moisture.make(initial_moisture, critical_moisture, evaporation_rate, moisture_width, dtype=dtype),
        muscles=muscles,
        tau=f(tau if float(tau) > 0 else DEFAULT_TAU),
        initial_damage=f(np.full(n_s, 1.0 if broken else 0.0)),
        upper_contour=jnp.asarray(mesh.upper_contour, jnp.int32),
        lower_contour=jnp.asarray(mesh.lower_contour, jnp.int32),
        corners=f(mesh.corners),
        mouth_width=mesh.mouth_width,
        fps=float(fps),
        steps_per_frame=int(spf),
        hard=hard,
    )


class SceneTrajectory(eqx.Module):
    """Per-frame result of :func:`simulate` (F frames).

    Attributes:
        u: (F, N, 3) node displacements (m); positions are ``nodes + u`` (:meth:`positions`).
        damage: (F, S) saliva damage. time: (F,) frame times (s). gap: (F, C) opening per contour
            column (:func:`contour_gap`). moisture: (F, S). threshold: (F, S) λ_c.
        max_stretch: (F, S) running max of λ − λ_c. first_nonfinite_step: first bad step or −1.
        nodes: (N, 3) reference nodes.
    """

    u: Array
    damage: Array
    time: Array
    gap: Array
    moisture: Array
    threshold: Array
    max_stretch: Array
    first_nonfinite_step: Array
    nodes: Array

    def positions(self) -> Array:
        return self.nodes[None] + self.u


def contour_gap(scene: Scene, u: Array) -> Array:
    """Opening per contour column: y(upper) − y(lower) − rest gap = u_y(upper) − u_y(lower)
    (deformed, front edge; ``u`` (..., N, 3)). Positive = open."""
    return u[..., scene.upper_contour, 1] - u[..., scene.lower_contour, 1]


def open_segments(scene: Scene, gap, damage, threshold: float = OPEN_THRESHOLD) -> np.ndarray:
    """(F, C − 1) bool: contour segment c (between contour entries c and c + 1) is open when the mean
    opening of its two ends exceeds ``threshold`` and the saliva of that column is not intact
    (mean damage over its layers < 0.5 still ties the lips there). NumPy, for analysis and tests."""
    gap = np.asarray(gap)
    damage = np.asarray(damage)
    seg = 0.5 * (gap[:, 1:] + gap[:, :-1]) > threshold
    cols = np.asarray(scene.saliva_column)
    total = np.zeros(seg.shape)
    count = np.zeros(seg.shape[1])
    np.add.at(total.T, cols, damage.T)
    np.add.at(count, cols, 1.0)
    glued = count > 0
    intact = np.zeros(seg.shape, bool)
    intact[:, glued] = total[:, glued] / count[glued] < 0.5
    return seg & ~intact


def count_openings(open_seg: np.ndarray) -> np.ndarray:
    """(F,) number of separate open intervals per frame of an (F, C − 1) open-segment array."""
    o = np.asarray(open_seg, bool)
    starts = o & ~np.concatenate([np.zeros((o.shape[0], 1), bool), o[:, :-1]], axis=1)
    return starts.sum(1)


class _State(NamedTuple):
    u: Array
    u_prev: Array
    damage: Array
    excess: Array  # running max of λ − λ_c
    bad: Array


def _report_frame(k, n_frames):
    import sys

    k = int(k) + 1
    if k == n_frames or k % max(1, n_frames // 10) == 0:
        print(f"  simulated frame {k}/{n_frames}", file=sys.stderr, flush=True)


@eqx.filter_jit
def _run(scene: Scene, n_frames: int, spf: int, hard: bool, progress: bool = False):
    model = scene.model
    dt = model.dt
    kernel = _Kernel.of(model)
    mass = lumped_mass(model)
    a, b, c = _central_difference_coefficients(mass, model.damping, dt)
    pattern = scene.muscles.force_pattern(mass)
    prescribed = model.bcs.prescribed
    n_tissue = model.num_elements - scene.saliva_elements.shape[0]  # saliva elements are last
    normal = scene.saliva_normal
    glue = scene.glue * scene.glue_scale
    ones = jnp.ones(n_tissue, model.dtype)
    dtype = model.dtype

    def threshold(t):
        return break_threshold(glue, scene.moisture.stickiness_at(t, hard=hard), scene.lambda_max)

    def step(s: _State, n):
        t = n.astype(dtype) * dt
        scale = jnp.concatenate([ones, 1.0 - s.damage])
        f_int, f_def = _internal_force_k(kernel, s.u, scale)
        r = scene.muscles.activation(t) * pattern
        u_next = a * (r - f_int) + b * s.u + c * s.u_prev
        u_next = jnp.where(prescribed, 0.0, u_next)
        lam = layer_stretch(f_def[:, :, n_tissue:], normal)
        lam_c = threshold(t)
        damage = damage_update(s.damage, lam, lam_c, scene.tau, hard=hard)
        excess = jnp.maximum(s.excess, lam - lam_c)
        bad = jnp.where((s.bad < 0) & ~jnp.all(jnp.isfinite(u_next)), n.astype(jnp.int32), s.bad)
        return _State(u_next, s.u, damage, excess, bad), None

    def frame(s: _State, k):
        s, _ = jax.lax.scan(step, s, k * spf + jnp.arange(spf, dtype=jnp.int32))
        if progress:
            jax.debug.callback(_report_frame, k, n_frames, ordered=True)
        t_end = ((k + 1) * spf).astype(dtype) * dt
        m = scene.moisture.at(t_end, hard=hard)
        out = (s.u.T, s.damage, s.excess, jnp.broadcast_to(m, s.damage.shape), threshold(t_end))
        return s, out

    zero = jnp.zeros((3, model.num_nodes), dtype)
    d0 = scene.initial_damage
    s0 = _State(zero, zero, d0, jnp.full_like(d0, -jnp.inf), jnp.asarray(-1, jnp.int32))
    s, (u, damage, excess, moist, thr) = jax.lax.scan(frame, s0, jnp.arange(n_frames, dtype=jnp.int32))
    time = (jnp.arange(1, n_frames + 1) * spf).astype(dtype) * dt
    return SceneTrajectory(
        u=u, damage=damage, time=time, gap=contour_gap(scene, u), moisture=moist, threshold=thr,
        max_stretch=excess, first_nonfinite_step=s.bad, nodes=model.nodes,
    )


def simulate(
    scene: Scene,
    duration: float | None = None,
    fps: float | None = None,
    *,
    n_frames: int | None = None,
    hard: bool | None = None,
    check_finite: bool = True,
    progress: bool = False,
) -> SceneTrajectory:
    """Run the scene from rest for ``duration`` seconds (or ``n_frames`` frames), one state per frame.

    Args:
        scene: the scene. duration: simulated time (s), rounded to whole frames (at least one).
        fps: must equal ``scene.fps`` if given (the time step was chosen to divide its frame period).
        n_frames: number of frames instead of ``duration``.
        hard: override ``scene.hard`` (hard-switch damage, exact moisture clamp).
        check_finite: raise :class:`~jaxlips.errors.SimulationError` on NaN/inf (skipped under
            transformations).
        progress: print "simulated frame k/n" on stderr about every tenth of the run.

    Memory grows only with the saved frames; ``lax.scan`` over frames, inner scan over the
    ``scene.steps_per_frame`` steps of a frame.
    """
    if fps is not None and abs(float(fps) - scene.fps) > 1e-9 * scene.fps:
        raise ValueError(
            f"fps={fps} differs from the scene's {scene.fps}: the time step was chosen to divide 1/{scene.fps} s; "
            "build the scene with make_scene(..., fps=...)"
        )
    if n_frames is None:
        if duration is None:
            raise ValueError("give duration or n_frames")
        if not (duration > 0 and math.isfinite(duration)):
            raise ValueError(f"duration must be positive, got {duration}")
        n_frames = max(1, round(duration * scene.fps))
    n_frames = int(n_frames)
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    traj = _run(scene, n_frames, scene.steps_per_frame, scene.hard if hard is None else bool(hard), bool(progress))
    if check_finite:
        try:
            bad = int(traj.first_nonfinite_step)
        except jax.errors.ConcretizationTypeError:
            bad = -1
        if bad >= 0:
            raise SimulationError(f"the sticky-lip simulation produced NaN/inf at step {bad} (t = {bad * scene.dt:.6g} s)")
    return traj
