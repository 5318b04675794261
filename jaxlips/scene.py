"""The sticky-lip scene: tissue + breaking saliva + moisture + muscles, and its simulation.

A :class:`Scene` bundles the TLED model of a :class:`~jaxlips.mesh.LipMesh` (tissue: neo-Hookean
μ = 800 Pa, K = 7000 Pa, ρ = 1050 kg/m³; saliva: μ = 7700 Pa, K = 191000 Pa, ρ = 1050 kg/m³;
mass damping 80 1/s; hourglass κ = 0.075; posterior surface and outer border fixed, no gravity),
the saliva layer (element ids, reference normals, glue field), the moisture model, the muscles and
the damage temperature. :func:`simulate` runs it and keeps one state per video frame.

Formulations (:data:`FORMULATIONS`): ``"scaled"`` (default) gives the slit row's node pairs added
inertia on their relative motion only (:mod:`jaxlips.slit_inertia`: the thin saliva layer and the
thin tissue beyond the corners no longer set the step), so the step is set by the rest of the model;
``"reference"`` is the saliva as plain solid elements with lumped masses at the paper's Δt = 1e-5 s.
Stable steps by power iteration (:func:`stable_time_step`, intact layer; reference → scaled): coarse
7.7e-5 → 2.8e-4 s, medium 5.0e-5 → 1.8e-4 s, paper 3.9e-5 → 1.4e-4 s. What limits the scaled scenes
is the saliva's hourglass control of its in-plane mode (pairs moving together, alternating along
the mouth: a stiffness ∝ K/t² of the 0.3 mm layer) and, with the layer broken, the tissue's first rows
(coarse 9.2e-4, medium 5.2e-4, paper 2.5e-4 s). That hourglass stiffness is part of the reference
physics (an intact layer's back elements hold through it: giving it the in-plane size's stiffness
opened the coarse ``single`` mouth to 0.26 W instead of the reference's 0.175 W), so it is kept.
Default steps (:data:`DEFAULT_DT`, ~0.7 of the stable step): coarse 1.9e-4, medium 1.25e-4,
paper 1.02e-4 s (other meshes: :func:`default_time_step`). Stable over glue 0.02–0.5, evaporation
1–1000 /s, muscle gain 20–200 m/s² (paper mesh 20–150) and λ_max 1.2–3 (tests/test_timestep.py);
beyond those gains the reference itself inverts elements, at the same instant as the scaled scene,
whatever the step.

Time step rule: the frame period 1/fps must be a whole number of steps, so
``steps_per_frame = ceil((1/fps) / dt_max)`` and ``dt = (1/fps) / steps_per_frame`` — the largest
step ≤ ``dt_max`` dividing the frame period. At 60 fps on the coarse mesh: 88 steps per frame,
Δt = 1.894e-4 s; reference: 1667 steps per frame, Δt = 9.998e-6 s.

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
central-difference update (lumped, then the slit pairs' 2×2 correction with β scaled by
(1 − d_{n−1}) too); then the damage is updated from the stretch at u_n: d_n =
max(d_{n−1}, σ((λ(u_n) − λ_c(t_n))/τ)). (The damage acts on the force one step later.)
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from .errors import SimulationError, UnstableTimeStepError
from .hexahedra import hex_geometry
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
from .slit_inertia import SlitInertia, apply_mass, correct_update, make_slit_inertia, solve_mass
from .tled import BoundaryConditions, TLEDModel, _central_difference_coefficients, _internal_force_k, _Kernel
from .tled import critical_time_step, lumped_mass, make_model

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
    "default_time_step",
    "REFERENCE_DT",
    "FORMULATIONS",
    "stable_time_step",
    "stable_step_estimate",
    "named_resolution",
    "tissue_time_step",
    "OPEN_THRESHOLD",
    "open_segments",
    "count_openings",
]

TISSUE_MU = 800.0
TISSUE_BULK = 7000.0
TISSUE_DENSITY = 1050.0
DAMPING = 80.0
HG_KAPPA = 0.075
#: Default time step (s) of the ``"scaled"`` formulation per named mouth mesh: ~0.7 of the stable
#: step the power iteration finds there (:func:`stable_time_step`, intact layer: coarse 2.79e-4,
#: medium 1.81e-4, paper 1.36e-4 s), which is set by the saliva's hourglass control of its in-plane
#: mode, with the tissue next (see the module doc). Other meshes: :func:`default_time_step`.
DEFAULT_DT = {"coarse": 1.9e-4, "medium": 1.25e-4, "paper": 1.02e-4}
#: The default step of a mesh that is not one of the named ones, as a share of its stable step.
STABLE_STEP_SHARE = 0.7
#: Time step (s) of the reference formulation (the saliva as plain solid elements; the paper's Δt).
REFERENCE_DT = 1e-5
#: ``"scaled"``: selective mass scaling of the slit row at the tissue's step (default);
#: ``"reference"``: today's solid saliva elements with lumped masses at Δt = 1e-5 s.
FORMULATIONS = ("scaled", "reference")
#: λ_max: λ_c = 1 + (λ_max − 1) g s. Calibrated so that the paper's glue values give its behaviour.
DEFAULT_LAMBDA_MAX = 1.8
#: A contour column is "open" where the opening (gap − rest gap) exceeds this (m).
OPEN_THRESHOLD = 5e-4


def frame_time_step(fps: float, dt_max: float = REFERENCE_DT) -> tuple[float, int]:
    """(dt, steps_per_frame): the largest step ≤ dt_max that divides the frame period 1/fps."""
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be positive, got {fps}")
    if not (dt_max > 0 and math.isfinite(dt_max)):
        raise ValueError(f"dt_max must be positive, got {dt_max}")
    period = 1.0 / fps
    n = max(1, math.ceil(period / dt_max * (1 - 1e-12)))
    return period / n, n


def _material(mesh: LipMesh):
    sal = np.asarray(mesh.region) == SALIVA
    return (np.where(sal, SALIVA_MU, TISSUE_MU), np.where(sal, SALIVA_BULK, TISSUE_BULK),
            np.where(sal, SALIVA_DENSITY, TISSUE_DENSITY))


def tissue_time_step(mesh: LipMesh) -> tuple[float, int]:
    """Element estimate min L/c (s) over the elements outside the slit row, and the element."""
    mu, bulk, rho = _material(mesh)
    _, slit, _ = mesh.slit_pairs()
    others = np.setdiff1d(np.arange(mesh.num_elements), slit)
    dt, e = critical_time_step(mesh.nodes, mesh.elements[others], mu[others], bulk[others], rho[others])
    return dt, int(others[e])


@functools.lru_cache(maxsize=1)
def _named_meshes() -> dict[str, LipMesh]:
    return {name: mouth_mesh(name) for name in DEFAULT_DT}


def named_resolution(mesh: LipMesh) -> str | None:
    """The name of ``mesh`` if it is one of :func:`~jaxlips.mesh.mouth_mesh`'s named meshes with
    the default geometry, else None."""
    for name, ref in _named_meshes().items():
        if ref.num_nodes == mesh.num_nodes and ref.num_elements == mesh.num_elements and np.array_equal(
            ref.elements, mesh.elements
        ) and np.allclose(ref.nodes, mesh.nodes, rtol=0, atol=1e-12):
            return name
    return None


#: Stable steps (s) of the named meshes' intact scenes by :func:`stable_time_step` (float64, 400
#: iterations), per formulation at its default step; tests/test_timestep.py checks them.
STABLE_DT = {
    "scaled": {"coarse": 2.79e-4, "medium": 1.81e-4, "paper": 1.36e-4},
    "reference": {"coarse": 7.72e-5, "medium": 5.04e-5, "paper": 3.85e-5},
}


def stable_step_estimate(scene: "Scene", mesh: LipMesh) -> float:
    """The stable step (s) of ``scene`` built on ``mesh``: :data:`STABLE_DT` for the named meshes,
    else :func:`stable_time_step` (a power iteration, a few seconds)."""
    name = named_resolution(mesh)
    if name is not None:
        return STABLE_DT[scene.formulation][name]
    return stable_time_step(scene)


def default_time_step(mesh: LipMesh, formulation: str = "scaled") -> float:
    """The default ``dt_max`` (s): :data:`REFERENCE_DT` for ``"reference"``; for ``"scaled"``
    :data:`DEFAULT_DT` on the named mouth meshes, else :data:`STABLE_STEP_SHARE` × the power-iteration
    stable step of the mesh's scene (a few seconds to compute), at most the tissue's element estimate."""
    if formulation == "reference":
        return REFERENCE_DT
    name = named_resolution(mesh)
    if name is not None:
        return DEFAULT_DT[name]
    probe = make_scene(mesh, dt_max=0.5 * tissue_time_step(mesh)[0], dtype=jnp.float32)
    return min(tissue_time_step(mesh)[0], STABLE_STEP_SHARE * stable_time_step(probe))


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
        inertia: the slit row's added relative inertia (:mod:`jaxlips.slit_inertia`), None for the
            reference formulation. formulation: ``"scaled"`` or ``"reference"`` (:data:`FORMULATIONS`).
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
    inertia: SlitInertia | None
    mouth_width: float = eqx.field(static=True)
    fps: float = eqx.field(static=True)
    steps_per_frame: int = eqx.field(static=True)
    hard: bool = eqx.field(static=True, default=False)
    formulation: str = eqx.field(static=True, default="scaled")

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
    dt_max: float | None = None,
    damping: float = DAMPING,
    dtype=jnp.float32,
    formulation: str = "scaled",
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
        fps, dt_max: video rate and the largest allowed time step (see :func:`frame_time_step`);
            default :data:`DEFAULT_DT` (``"scaled"``) or :data:`REFERENCE_DT` (``"reference"``).
        formulation: ``"scaled"`` (default: selective mass scaling of the slit row, the step set by
            the tissue) or ``"reference"`` (the saliva as plain solid elements, lumped masses; needs
            Δt ≤ ~2e-5 s).

    Raises:
        UnstableTimeStepError: Δt above the element estimate of the elements that set it (every
            element for ``"reference"``, those outside the slit row for ``"scaled"``).
    """
    if isinstance(mesh, str):
        mesh = mouth_mesh(mesh)
    if float(lambda_max) < 1:
        raise ValueError(f"lambda_max must be >= 1, got {lambda_max}")
    if float(tau) < 0:
        raise ValueError(f"tau must be >= 0, got {tau}")
    hard = bool(hard or float(tau) == 0.0)
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {', '.join(map(repr, FORMULATIONS))}, got {formulation!r}")
    scaled = formulation == "scaled"
    if dt_max is None:
        dt_max = default_time_step(mesh, formulation)
    dt, spf = frame_time_step(fps, dt_max)
    sal = np.asarray(mesh.region) == SALIVA
    mu, bulk, rho = _material(mesh)
    bcs = BoundaryConditions.free(mesh.num_nodes)
    prescribed = np.zeros((3, mesh.num_nodes), bool)
    prescribed[:, mesh.fixed_nodes] = True
    bcs = eqx.tree_at(lambda b: b.prescribed, bcs, prescribed)
    # The model holds the tissue elements first and the saliva elements last, in the order of
    # mesh.saliva_elements, so the step reads the saliva's F and applies its damage through static
    # slices instead of a gather and a scatter (measured on the paper mesh: 543 -> 461 µs per step).
    tissue = np.flatnonzero(~sal)
    order = np.concatenate([tissue, np.asarray(mesh.saliva_elements)])
    pairs, slit, pair_of = mesh.slit_pairs()
    if scaled:  # the slit row is stabilised by its added inertia: check the other elements
        dt_crit, e = tissue_time_step(mesh)
        if dt > dt_crit:
            raise UnstableTimeStepError(
                f"time step {dt:.3g} s exceeds the critical time step {dt_crit:.3g} s of tissue element "
                f"{e} (outside the slit row); use dt_max <= {dt_crit:.3g} s"
            )
    model = make_model(
        mesh.nodes, mesh.elements[order], mu=mu[order], bulk=bulk[order], density=rho[order], dt=dt,
        damping=damping, hg_kappa=HG_KAPPA, bcs=bcs, dtype=dtype,
        check_time_step="off" if scaled else "error",
    )
    inertia = None
    if scaled:
        thickness = mesh.nodes[pairs[pair_of[:, 0], 1], 1] - mesh.nodes[pairs[pair_of[:, 0], 0], 1]
        vol = hex_geometry(mesh.nodes, mesh.elements[slit]).volume
        stiff = (bulk[slit] + 4.0 * mu[slit] / 3.0) * vol / thickness**2
        sal_pos = {int(el): i for i, el in enumerate(mesh.saliva_elements)}
        sal_index = np.array([sal_pos.get(int(el), -1) for el in slit])
        inertia = make_slit_inertia(pairs, pair_of, stiff, sal_index, dt, dtype=dtype)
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
        inertia=inertia,
        mouth_width=mesh.mouth_width,
        fps=float(fps),
        steps_per_frame=int(spf),
        hard=hard,
        formulation=formulation,
    )


@eqx.filter_jit
def _power_iteration(scene: Scene, damage: Array, iterations: int) -> Array:
    model = scene.model
    kernel = _Kernel.of(model)
    mass = lumped_mass(model)
    free = ~model.bcs.prescribed
    n_tissue = model.num_elements - scene.saliva_elements.shape[0]
    scale = jnp.concatenate([jnp.ones(n_tissue, model.dtype), 1.0 - damage])
    beta = None if scene.inertia is None else scene.inertia.beta(damage)
    zero = jnp.zeros((3, model.num_nodes), model.dtype)

    def stiffness(v):
        return jax.jvp(lambda u: _internal_force_k(kernel, u, scale)[0], (zero,), (v,))[1]

    def body(v, _):
        w = jnp.where(free, solve_mass(scene.inertia, beta, mass, stiffness(v)), 0.0)
        return w / jnp.sqrt(jnp.sum(w * w)), None

    v0 = jnp.where(free, jnp.sin(jnp.arange(3 * model.num_nodes, dtype=model.dtype).reshape(3, -1) * 1.2345), 0.0)
    v, _ = jax.lax.scan(body, v0 / jnp.sqrt(jnp.sum(v0 * v0)), None, length=iterations)
    lam = jnp.sum(v * stiffness(v)) / jnp.sum(v * apply_mass(scene.inertia, beta, mass, v))
    return 2.0 / jnp.sqrt(lam)


def stable_time_step(scene: Scene, *, iterations: int = 400, damage: ArrayLike | None = None) -> float:
    """Stable step 2/ω_max (s) of the scene's undamped central differences at rest: ω_max² the largest
    eigenvalue of M⁻¹K, K the stiffness at rest with the saliva scaled by (1 − ``damage``) (default:
    the scene's initial damage) and M the scene's mass matrix (lumped, plus the slit row's pair
    blocks for ``"scaled"``), by power iteration. Mass damping only widens the stable range.

    A linearised estimate: large deformations stiffen the tissue in compression, so keep Δt below it
    (the default step is ≤ 0.7 of it on every mouth mesh, see the module doc).
    """
    d = scene.initial_damage if damage is None else jnp.asarray(damage, scene.dtype)
    return float(_power_iteration(scene, d, int(iterations)))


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
    inertia = scene.inertia

    def threshold(t):
        return break_threshold(glue, scene.moisture.stickiness_at(t, hard=hard), scene.lambda_max)

    def step(s: _State, n):
        t = n.astype(dtype) * dt
        scale = jnp.concatenate([ones, 1.0 - s.damage])
        f_int, f_def = _internal_force_k(kernel, s.u, scale)
        r = scene.muscles.activation(t) * pattern
        u_next = a * (r - f_int) + b * s.u + c * s.u_prev
        if inertia is not None:
            u_next = correct_update(inertia, inertia.beta(s.damage), u_next, s.u, s.u_prev, a, dt)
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
