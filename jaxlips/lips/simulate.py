"""Running a lip scene: the central-difference integrator with breaking saliva, one state per frame.

Order within one step n (t = nΔt): the deformation gradients at u_n; the layer's filtered stretch
λ̄_n = λ̄_{n−1} + (1 − e^(−Δt/T_f))(λ(u_n) − λ̄_{n−1}) and the damage
d_n = max(d_{n−1}, σ((λ̄_n − λ_c(t_n))/τ)) (:mod:`jaxlips.lips.saliva`; with ``scene.event`` the
hard switch with its break instants' derivatives, d_n = max(d_{n−1}, clip(e_n/(e_n − e_{n−1}), 0, 1)),
e = λ̄ − λ_c); the internal force with the
saliva scaled by (1 − d_n) (the damage acts in the step it is reached: with a one-step lag the
scaled formulation's opening trailed the reference's by 0.022 W in height on the coarse ``double``,
0.0014 W without);
the central-difference update (:func:`jaxlips.fem.integrator.central_difference`: lumped, then the
slit pairs' 2×2 correction with β scaled by (1 − d_{n−1})).
Where the saliva is broken, lip–lip contact adds its force, and where the lips touch again the
damage first relaxes (re-forming), then the breaking applies: d_n = max(heal(d_{n−1}), D(λ̄_n))
(:mod:`jaxlips.lips.contact`). The glue field is ``scene.glue_strength · scene.glue_pattern``.
"""

from __future__ import annotations

import math
import sys
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from jaxlips.errors import SimulationError
from jaxlips.fem.integrator import central_difference, rollout
from jaxlips.fem.kernels import ElementKernel, kernel_force_with, lumped_mass
from jaxlips.lips.contact import contact_force, contact_stiffness, heal
from jaxlips.lips.saliva import break_threshold, damage_update, event_damage_update, layer_stretch
from jaxlips.lips.scene import Scene
from jaxlips.lips.slit_inertia import correct_update

__all__ = ["SceneTrajectory", "simulate", "contour_gap"]


class SceneTrajectory(eqx.Module):
    """Per-frame result of :func:`simulate` (F frames).

    Attributes:
        u: (F, N, 3) node displacements (m); positions are ``nodes + u`` (:meth:`positions`).
        damage: (F, S) saliva damage. time: (F,) frame times (s). gap: (F, C) opening per contour
            column (:func:`contour_gap`). moisture: (F, S). threshold: (F, S) λ_c.
        max_stretch: (F, S) running max of λ − λ_c. first_nonfinite_step: first bad step or −1.
        nodes: (N, 3) reference nodes. initial_damage: (S,) the damage at the first (rest) state.
        origin: the clip time (s) of the rest state (``scene.time_origin``); frame k is at
            ``origin + (k + 1)/fps``.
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
    initial_damage: Array
    origin: Array

    def positions(self) -> Array:
        """(F, N, 3) deformed node positions (m)."""
        return self.nodes[None] + self.u

    def with_rest(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """NumPy positions (F+1, N, 3), damage (F+1, S) and times (F+1,) with the rest frame (t = 0)
        first (at :attr:`origin`): what a video of the run shows, from the closed mouth on."""
        nodes = np.asarray(self.nodes)
        pos = np.concatenate([nodes[None], nodes[None] + np.asarray(self.u)])
        damage = np.asarray(self.damage)
        dam = np.concatenate([np.asarray(self.initial_damage, damage.dtype)[None], damage])
        t = np.concatenate([[float(self.origin)], np.asarray(self.time, float)])
        return pos, dam, t


def contour_gap(scene: Scene, u: Array) -> Array:
    """Opening per contour column: y(upper) − y(lower) − rest gap = u_y(upper) − u_y(lower)
    (deformed, front edge; ``u`` (..., N, 3)). Positive = open."""
    return u[..., scene.upper_contour, 1] - u[..., scene.lower_contour, 1]


class _Aux(NamedTuple):
    """What the scene carries from step to step besides the displacements."""

    damage: Array  # (S,) saliva damage
    excess: Array  # (S,) running max of λ − λ_c
    stretch: Array  # (S,) the layer's stretch λ, low-pass filtered (what breaks the layer)


def _integrator(scene: Scene, hard: bool):
    """The scene's ``init``, ``step`` and per-frame ``save`` (traced into the callers' programs)."""
    model = scene.model
    dt = model.dt
    dtype = model.dtype
    kernel = ElementKernel.of(model)
    mass = lumped_mass(model)
    pattern = scene.muscles.force_pattern(mass)
    prescribed = model.bcs.prescribed
    n_tissue = model.num_elements - scene.saliva_elements.shape[0]  # saliva elements are last
    normal = scene.saliva_normal
    glue = scene.glue
    ones = jnp.ones(n_tissue, dtype)
    inertia = scene.inertia
    origin = scene.time_origin
    contact = scene.contact
    k_contact = contact_stiffness(mass, contact, dt)
    follow = -jnp.expm1(-dt / scene.break_filter_time)  # 1 − exp(−Δt/T_f): 1 (no filter) at T_f = 0
    spf = scene.steps_per_frame

    def threshold(t):
        return break_threshold(glue, scene.moisture.stickiness_at(t, hard=hard), scene.lambda_max)

    def force(u, aux: _Aux, n):
        t = origin + n.astype(dtype) * dt
        stick = scene.moisture.stickiness_at(t, hard=hard)
        lam_c = break_threshold(glue, stick, scene.lambda_max)

        def breaking(f_def):
            lam = aux.stretch + follow * (layer_stretch(f_def[:, :, n_tissue:], normal) - aux.stretch)
            healed = heal(contact, aux.damage, lam, stick, dt, hard=hard)
            if scene.event and not hard:
                previous = aux.stretch - threshold(t - dt)
                damage = event_damage_update(healed, lam - lam_c, previous)
            else:
                damage = damage_update(healed, lam, lam_c, scene.tau, hard=hard)
            new = _Aux(damage, jnp.maximum(aux.excess, lam - lam_c), lam)
            return jnp.concatenate([ones, 1.0 - damage]), new

        f_int, _, new = kernel_force_with(kernel, u, breaking)
        f_contact = contact_force(contact, u, new.damage, k_contact)
        return scene.muscles.activation(t) * pattern - f_int + f_contact, new

    def correct(u_next, state, a):
        return correct_update(inertia, inertia.beta(state.aux.damage), u_next, state.u, state.u_prev, a, dt)

    def constrain(u_next, n):
        return jnp.where(prescribed, 0.0, u_next)

    init, step = central_difference(force, mass, model.damping, dt, correct=None if inertia is None else correct,
                                    constrain=constrain)

    def save(s, k):
        t_end = origin + ((k + 1) * spf).astype(dtype) * dt
        m = scene.moisture.at(t_end, hard=hard)
        return s.u.T, s.aux.damage, s.aux.excess, jnp.broadcast_to(m, s.aux.damage.shape), threshold(t_end)

    return init, step, save


@eqx.filter_jit
def _start(scene: Scene):
    """The state at rest: no displacement, the initial damage, no stretch yet."""
    init, _, _ = _integrator(scene, False)
    d0 = scene.initial_damage
    return init(jnp.zeros((3, scene.model.num_nodes), scene.model.dtype),
                _Aux(d0, jnp.full_like(d0, -jnp.inf), jnp.ones_like(d0)))


@eqx.filter_jit
def _frames(scene: Scene, state, first: Array, n_frames: int, hard: bool):
    """``n_frames`` frames from ``state``, numbered from ``first`` (traced: every part of a run in
    parts is the same program): (state after them, the saved frames)."""
    _, step, save = _integrator(scene, hard)
    return rollout(step, state, n_frames, scene.steps_per_frame, save, first_frame=first)


@eqx.filter_jit
def _trajectory(scene: Scene, state, saved, n_frames: int) -> SceneTrajectory:
    """The run's first ``n_frames`` saved frames as a :class:`SceneTrajectory` (a bad step in the
    frames beyond them, a run in parts' last padding, is not reported)."""
    u, damage, excess, moist, thr = (x[:n_frames] for x in saved)
    dt = scene.model.dt
    origin = scene.time_origin
    time = origin + (jnp.arange(1, n_frames + 1) * scene.steps_per_frame).astype(scene.model.dtype) * dt
    bad = jnp.where(state.bad < n_frames * scene.steps_per_frame, state.bad, -1)
    return SceneTrajectory(
        u=u, damage=damage, time=time, gap=contour_gap(scene, u), moisture=moist, threshold=thr,
        max_stretch=excess, first_nonfinite_step=bad, nodes=scene.model.nodes, initial_damage=scene.initial_damage,
        origin=origin,
    )


#: :func:`simulate` with ``progress`` runs in this many parts at most (one compiled program for all of
#: them, the last padded to the same length), reporting after each: a report from inside the program
#: (a host callback) would keep JAX's persistent compilation cache from storing it.
PROGRESS_PARTS = 10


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
    """Run the scene from rest (at ``scene.time_origin``) for ``duration`` seconds (or ``n_frames`` frames), one state per frame.

    Args:
        scene: the scene. duration: simulated time (s), rounded to whole frames (at least one).
        fps: must equal ``scene.fps`` if given (the time step was chosen to divide its frame period).
        n_frames: number of frames instead of ``duration``.
        hard: override ``scene.hard`` (hard-switch damage, exact moisture clamp).
        check_finite: raise :class:`~jaxlips.errors.SimulationError` on NaN/inf (skipped under
            transformations).
        progress: print "simulated frame k/n" on stderr about every tenth of the run (the run in
            :data:`PROGRESS_PARTS` parts, one compiled program; not under a transformation).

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
    hard = scene.hard if hard is None else bool(hard)
    state = _start(scene)
    part = -(-n_frames // PROGRESS_PARTS) if progress else n_frames  # without progress: one part
    parts = []
    for i in range(-(-n_frames // part)):
        state, out = _frames(scene, state, jnp.asarray(i * part, jnp.int32), part, hard)
        parts.append(out)
        if progress:
            jax.block_until_ready(out)
            print(f"  simulated frame {min((i + 1) * part, n_frames)}/{n_frames}", file=sys.stderr, flush=True)
    saved = jax.tree.map(lambda *xs: jnp.concatenate(xs), *parts) if len(parts) > 1 else parts[0]
    traj = _trajectory(scene, state, saved, n_frames)
    if check_finite:
        try:
            bad = int(traj.first_nonfinite_step)
        except jax.errors.ConcretizationTypeError:
            bad = -1
        if bad >= 0:
            t_bad = float(scene.time_origin) + bad * scene.dt
            raise SimulationError(f"the sticky-lip simulation produced NaN/inf at step {bad} (t = {t_bad:.6g} s)")
    return traj
