"""The sticky-lip scene: tissue + breaking saliva + moisture + muscles, on its mesh.

A :class:`Scene` bundles the TLED model of a :class:`~jaxlips.lips.mesh.LipMesh` (tissue: neo-Hookean
μ = 800 Pa, K = 7000 Pa, ρ = 1050 kg/m³; saliva: μ = 7700 Pa, K = 191000 Pa, ρ = 1050 kg/m³;
mass damping 80 1/s; hourglass κ = 0.075; posterior surface and outer border fixed, no gravity),
the saliva layer (element ids, reference normals, glue field), the moisture model, the muscles and
the damage temperature, and the mesh itself (for the metrics, renders and reports).
:func:`jaxlips.lips.simulate.simulate` runs it and keeps one state per video frame.

Formulations (:data:`FORMULATIONS`): ``"scaled"`` (default) gives the slit row's node pairs added
inertia on their relative motion only (:mod:`jaxlips.lips.slit_inertia`: the thin saliva layer and the
thin tissue beyond the corners no longer set the step), so the step is set by the rest of the model;
``"reference"`` is the saliva as plain solid elements with lumped masses at the paper's Δt = 1e-5 s.
Stable steps by power iteration (:func:`~jaxlips.lips.timestep.stable_time_step`, intact layer; reference → scaled): coarse
7.7e-5 → 2.8e-4 s, medium 5.0e-5 → 1.8e-4 s, paper 3.9e-5 → 1.4e-4 s. What limits the scaled scenes
is the saliva's hourglass control of its in-plane mode (pairs moving together, alternating along
the mouth: a stiffness ∝ K/t² of the 0.3 mm layer) and, with the layer broken, the tissue's first rows
(coarse 9.2e-4, medium 5.2e-4, paper 2.5e-4 s). That hourglass stiffness is part of the reference
physics (an intact layer's back elements hold through it: giving it the in-plane size's stiffness
opened the coarse ``single`` mouth to 0.26 W instead of the reference's 0.175 W), so it is kept.
Default steps (:data:`~jaxlips.lips.timestep.DEFAULT_DT`, ~0.7 of the stable step): coarse 2.05e-4, medium 1.25e-4,
paper 1.02e-4 s (other meshes: :func:`~jaxlips.lips.timestep.default_time_step`). Stable over glue
0.02–0.5, evaporation 1–1000 /s, muscle gain 20–200 m/s² (paper mesh 20–150) and λ_max 1.2–3
(tests/lips/test_timestep.py);
beyond those gains the reference itself inverts elements, at the same instant as the scaled scene,
whatever the step.

The frame-dividing time step rule: :mod:`jaxlips.lips.timestep`.

The parameters a fit can change are array leaves, listed once in :class:`~jaxlips.lips.parameters.LipParameters`
and set with :meth:`Scene.with_parameters` (the glue field is ``glue_strength · glue_pattern``, so the
glue strength is one number under one name). Forward-mode derivatives (``jax.jvp``) through them cost
a constant multiple of a run with memory flat in the number of steps.

Calibration (measured on this CPU, float32, 60 fps): muscle gain 80 m/s² (default set, see
:mod:`jaxlips.lips.muscles`) opens the ``nonsticky`` mouth to 0.265 of its width by 0.3 s on the coarse
mesh and 0.291 at paper resolution (plateau from ~0.25 s, the end of the activation ramp).
λ_max = 1.8, so the paper's glue 0.08 breaks at λ_c = 1.064 and the central 0.18 at 1.144 (the
saliva, K = 191 kPa, is much stiffer than the tissue: an intact layer stretches only ~10–15 % under the
full muscle pull, an isolated central bridge ~16 %). Damage temperature τ = 0.03 (stretch units) with
the zero-at-rest sigmoid of :func:`jaxlips.lips.saliva.damage_update`: the smallest τ at which forward-mode
derivatives through the breaking agree with central differences to ≤ 1e-4 on the coarse mesh (τ = 0.01
gave 6e-4 at the best FD step, τ = 0.002 did not converge). The smooth damage at this τ starts
softening the layer well before λ_c, which blurs the double-opening behaviour, so the presets
(:mod:`jaxlips.lips.presets`) use the hard switch for forward animations. Hard switch, coarse mesh:
``single`` opens at the centre at frame 8 and zips out to the last glued columns by frame 11;
``double`` (its two-stage activation, :data:`jaxlips.lips.presets.DOUBLE_ACTIVATION`) shows two
openings from frame 15 and one from frame 46 (frame 1 at 1/60 s; the paper: ~45).

The simulation itself: :mod:`jaxlips.lips.simulate`; its time step: :mod:`jaxlips.lips.timestep`.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxlips.errors import UnstableTimeStepError
from jaxlips.fem.hexahedra import hex_geometry
from jaxlips.fem.model import BoundaryConditions, TLEDModel, make_model
from jaxlips.lips.activation import ActivationCurve
from jaxlips.lips.constants import BREAK_FILTER_TIME, DAMPING, DEFAULT_LAMBDA_MAX, DEFAULT_TAU, GLUE_STRENGTH, HG_KAPPA
from jaxlips.lips.contact import HEAL_TIME, LipContact, make_contact
from jaxlips.lips.mesh import SALIVA, LipMesh, mouth_mesh
from jaxlips.lips.moisture import Moisture
from jaxlips.lips.muscles import DEFAULT_MUSCLE_GAIN, DEFAULT_ONSET, DEFAULT_RISE, MuscleSet, default_muscles
from jaxlips.lips.parameters import PARAMETER_INFO, LipParameters, apply_parameters, scene_parameters
from jaxlips.lips.glue_profile import GlueProfile
from jaxlips.lips.saliva import glue_pattern as make_glue_pattern
from jaxlips.lips.slit_inertia import SlitInertia, make_slit_inertia
from jaxlips.lips.timestep import FORMULATIONS, default_time_step, frame_time_step, materials, tissue_time_step

__all__ = ["Scene", "make_scene"]


class Scene(eqx.Module):
    """A sticky-lip scene (see the module doc). Build it with :func:`make_scene`.

    Attributes (S saliva elements, C contour columns):
        model: the TLED model (materials per element, fixed nodes as prescribed zero displacement);
            its elements are the mesh's tissue elements followed by its saliva elements, in the
            order of ``saliva_elements``.
        saliva_elements: (S,) element ids in the mesh. saliva_normal: (S, 3) reference layer normals.
        saliva_position: (S,) x / (mouth_width/2) of each saliva element.
        glue_strength: the glue strength g of the base layer (fit). glue_pattern: (S,) glue relative to
            it (1 on the base layer; the glue field is their product). lambda_max: λ_max (fit).
        moisture: :class:`~jaxlips.lips.moisture.Moisture`. muscles: :class:`~jaxlips.lips.muscles.MuscleSet`.
        tau: damage temperature τ. break_filter_time: T_f (s), the low-pass filter of the stretch
            that breaks the layer (:mod:`jaxlips.lips.saliva`). initial_damage: (S,) damage at the first state.
        time_origin: the clip time (s) of the first state, the mouth at rest: the muscles' onset and
            the moisture M(t) = M₀ − φt are on the clip's clock, so a run that starts at a later
            instant (a fit of a window of a clip) sees the moisture of that instant.
        upper_contour, lower_contour: (C,) front-edge node ids (left → right).
        corners: (2, 3), mouth_width: natural mouth width (m).
        fps, steps_per_frame: video rate and steps per frame (dt = model.dt).
        hard: zero-temperature (hard switch) damage and exact moisture clamp.
        event: the hard switch with its break instants' derivatives (:func:`~jaxlips.lips.saliva.event_damage_update`),
            instead of the smooth damage of temperature ``tau``; ignored when ``hard``.
        glue_profile: a fitted glue profile (:class:`~jaxlips.lips.glue_profile.GlueProfile`) that
            replaces the glue pattern, or None.
        inertia: the slit row's added relative inertia (:mod:`jaxlips.lips.slit_inertia`), None for the
            reference formulation. contact: lip–lip contact and the re-forming of broken saliva
            (:mod:`jaxlips.lips.contact`). formulation: ``"scaled"`` or ``"reference"`` (:data:`FORMULATIONS`).
    """

    model: TLEDModel
    saliva_elements: Array
    saliva_normal: Array
    saliva_position: Array
    saliva_column: Array
    glue_strength: Array
    glue_pattern: Array
    lambda_max: Array
    moisture: Moisture
    muscles: MuscleSet
    tau: Array
    break_filter_time: Array
    initial_damage: Array
    time_origin: Array
    upper_contour: Array
    lower_contour: Array
    corners: Array
    inertia: SlitInertia | None
    contact: LipContact
    mesh: LipMesh = eqx.field(static=True)
    mouth_width: float = eqx.field(static=True)
    fps: float = eqx.field(static=True)
    steps_per_frame: int = eqx.field(static=True)
    hard: bool = eqx.field(static=True, default=False)
    event: bool = eqx.field(static=True, default=False)
    formulation: str = eqx.field(static=True, default="scaled")
    glue_profile: GlueProfile | None = None

    @property
    def dt(self) -> float:
        return self.model.dt

    @property
    def dtype(self):
        return self.model.dtype

    @property
    def glue(self) -> Array:
        """(S,) the glue field g per saliva element: ``glue_strength · glue_pattern``, or with a
        fitted :attr:`glue_profile` ``glue_strength · profile.relative()`` (mean 1 over the glued part)."""
        if self.glue_profile is not None:
            return self.glue_strength * self.glue_profile.relative()
        return self.glue_strength * self.glue_pattern

    def with_glue_profile(self, n: int, *, symmetric: bool = False) -> "Scene":
        """The scene with a flat fitted glue profile of ``n`` coefficients on its glued elements
        (:class:`~jaxlips.lips.glue_profile.GlueProfile`): the glue strength uniform over the elements
        whose pattern is not 0. A uniform pattern (``single``) is unchanged until the coefficients move;
        a non-uniform one (``double``'s central patch) is replaced by the flat profile."""
        profile = GlueProfile.flat(self.mesh, n, glued=self.glue_pattern, symmetric=symmetric, dtype=self.dtype)
        return dataclasses.replace(self, glue_profile=profile)

    def with_parameters(self, params: LipParameters | None = None, **values) -> "Scene":
        """The scene with new parameter values: a :class:`~jaxlips.lips.parameters.LipParameters`
        and/or its fields by name (``glue_strength=0.1, evaporation_rate=50``)."""
        if values:
            unknown = [k for k in values if k not in PARAMETER_INFO]
            if unknown:
                raise ValueError(f"unknown parameter(s) {', '.join(unknown)}: use {', '.join(PARAMETER_INFO)}")
            params = dataclasses.replace(params or LipParameters(), **values)
        return apply_parameters(self, params or LipParameters())

    def parameters(self, names=None) -> LipParameters:
        """The scene's current parameter values (default: all) as a LipParameters."""
        return scene_parameters(self, names)

    def starting_at(self, time_origin: float) -> "Scene":
        """The scene run from the clip time ``time_origin`` (s) on, at rest there."""
        return eqx.tree_at(lambda s: s.time_origin, self, jnp.asarray(time_origin, self.dtype))


def make_scene(
    mesh: LipMesh | str = "paper",
    *,
    glue_strength: float = GLUE_STRENGTH,
    glue_pattern="uniform",
    lambda_max: float = DEFAULT_LAMBDA_MAX,
    initial_moisture: ArrayLike = 100.0,
    critical_moisture: float = 100.0,
    evaporation_rate: ArrayLike = 0.0,
    moisture_width: float | None = None,
    muscles: MuscleSet | None = None,
    muscle_gain: float = DEFAULT_MUSCLE_GAIN,
    onset: float = DEFAULT_ONSET,
    rise: float = DEFAULT_RISE,
    activation: ActivationCurve | None = None,
    heal_time: float = HEAL_TIME,
    tau: float = DEFAULT_TAU,
    break_filter_time: float = BREAK_FILTER_TIME,
    hard: bool = False,
    event: bool = False,
    broken: bool = False,
    fps: float = 60.0,
    dt_max: float | None = None,
    damping: float = DAMPING,
    dtype=jnp.float32,
    formulation: str = "scaled",
    time_origin: float = 0.0,
) -> Scene:
    """Build a :class:`Scene`.

    Args:
        mesh: a LipMesh or a resolution name for :func:`~jaxlips.lips.mesh.mouth_mesh`.
        glue_strength: the glue strength g of the base saliva layer (dimensionless; the paper's 0.08).
        glue_pattern: the glue relative to ``glue_strength`` (:func:`~jaxlips.lips.saliva.glue_pattern`):
            ``"uniform"``, ``"central"`` (the paper's 0.18/0.08 on the central elements) or an (S,) array.
        lambda_max: see the module doc. tau: damage temperature (τ = 0 → ``hard``).
        break_filter_time: T_f (s) of the stretch the layer breaks on (:mod:`jaxlips.lips.saliva`;
            default :data:`~jaxlips.lips.constants.BREAK_FILTER_TIME`, 0: the raw stretch).
        initial_moisture, critical_moisture, evaporation_rate, moisture_width: :class:`Moisture`.
        muscles: a MuscleSet (default :func:`~jaxlips.lips.muscles.default_muscles` with
            ``muscle_gain``, ``onset``, ``rise``).
        activation: an :class:`~jaxlips.lips.activation.ActivationCurve` a(t) for the muscles instead
            of the one ramp (speech: pull and release); ``onset`` shifts it.
        heal_time: T_heal (s) of the re-forming of broken saliva where the lips touch again
            (:mod:`jaxlips.lips.contact`); ``inf``: breaking only, as the paper.
        hard: hard-switch damage and exact moisture clamp (forward runs).
        event: the hard switch with the derivative of its break instant instead of the smooth damage
            of temperature ``tau`` (:func:`~jaxlips.lips.saliva.event_damage_update`; what fits use:
            their curves are the hard switch's, so they fit what ``jaxlips simulate`` renders).
        broken: start with the whole layer broken (no stickiness at all: the ``nonsticky`` preset; its
            film never re-forms, whatever ``heal_time``).
        fps, dt_max: video rate and the largest allowed time step (see :func:`frame_time_step`);
            default :data:`DEFAULT_DT` (``"scaled"``) or :data:`REFERENCE_DT` (``"reference"``).
        formulation: ``"scaled"`` (default: selective mass scaling of the slit row, the step set by
            the tissue) or ``"reference"`` (the saliva as plain solid elements, lumped masses; needs
            Δt ≤ ~2e-5 s).
        time_origin: the clip time (s) of the first (rest) state; see :class:`Scene`.

    Raises:
        UnstableTimeStepError: Δt above the element estimate of the elements that set it (every
            element for ``"reference"``, those outside the slit row for ``"scaled"``).
    """
    if isinstance(mesh, str):
        mesh = mouth_mesh(mesh)
    if not float(glue_strength) >= 0:
        raise ValueError(f"glue_strength must be >= 0, got {glue_strength}")
    if float(lambda_max) < 1:
        raise ValueError(f"lambda_max must be >= 1, got {lambda_max}")
    if float(tau) < 0:
        raise ValueError(f"tau must be >= 0, got {tau}")
    if not float(break_filter_time) >= 0:
        raise ValueError(f"break_filter_time must be >= 0, got {break_filter_time}")
    hard = bool(hard or float(tau) == 0.0)
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation must be one of {', '.join(map(repr, FORMULATIONS))}, got {formulation!r}")
    scaled = formulation == "scaled"
    if dt_max is None:
        dt_max = default_time_step(mesh, formulation)
    dt, spf = frame_time_step(fps, dt_max)
    sal = np.asarray(mesh.region) == SALIVA
    mu, bulk, rho = materials(mesh)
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
        muscles = default_muscles(mesh, gain=muscle_gain, onset=onset, rise=rise, dtype=dtype, curve=activation)
    elif activation is not None:
        muscles = muscles.with_curve(activation)
    n_s = len(mesh.saliva_elements)
    return Scene(
        model=model,
        saliva_elements=jnp.asarray(mesh.saliva_elements, jnp.int32),
        saliva_normal=f(mesh.saliva_normal),
        saliva_position=f(mesh.saliva_position),
        saliva_column=jnp.asarray(mesh.saliva_column, jnp.int32),
        glue_strength=f(glue_strength),
        glue_pattern=f(make_glue_pattern(mesh, glue_pattern)),
        lambda_max=f(lambda_max),
        moisture=Moisture.make(initial_moisture, critical_moisture, evaporation_rate, moisture_width, dtype=dtype),
        muscles=muscles,
        tau=f(tau if float(tau) > 0 else DEFAULT_TAU),
        break_filter_time=f(break_filter_time),
        initial_damage=f(np.full(n_s, 1.0 if broken else 0.0)),
        time_origin=f(time_origin),
        upper_contour=jnp.asarray(mesh.upper_contour, jnp.int32),
        lower_contour=jnp.asarray(mesh.lower_contour, jnp.int32),
        corners=f(mesh.corners),
        inertia=inertia,
        contact=make_contact(mesh, np.inf if broken else heal_time, dtype=dtype),
        mesh=mesh,
        mouth_width=mesh.mouth_width,
        fps=float(fps),
        steps_per_frame=int(spf),
        hard=hard,
        event=bool(event) and not hard,
        formulation=formulation,
    )


