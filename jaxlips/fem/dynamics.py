"""Explicit dynamics of a NiftySim model (:class:`~jaxlips.fem.model.TLEDModel`) under its load curves.

The loads are NiftySim's: nodal forces and gravity with their load shapes, and prescribed
displacements (``Fix``/``Disp``) set after every update, with NiftySim's one-step lag of the
external force (R⁰ = 0). The update is :func:`jaxlips.fem.integrator.central_difference`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxlips.errors import SimulationError
from jaxlips.fem.integrator import central_difference, rollout
from jaxlips.fem.kernels import ElementKernel, kernel_force, lumped_mass
from jaxlips.fem.loads import load_amplitude
from jaxlips.fem.model import TLEDModel

__all__ = ["Trajectory", "simulate_model", "niftysim_num_updates"]


class Trajectory(eqx.Module):
    """Result of :func:`simulate_model`.

    Attributes:
        u: (F, N, 3) displacements at the saved frames (m).
        steps: (F,) number of updates completed at each saved frame.
        time: (F,) time of each saved frame (s), ``steps · dt``.
        u_final: (N, 3) displacement after the last update.
        first_nonfinite_step: index of the first update that produced NaN/inf, or −1.
    """

    u: Array
    steps: Array
    time: Array
    u_final: Array
    first_nonfinite_step: Array


def niftysim_num_updates(total_time: float, dt: float) -> int:
    """NiftySim's number of updates: N + 1 with N = int(T/Δt + 0.5)."""
    return int(total_time / dt + 0.5) + 1


def _external_force_t(model: TLEDModel, mass: Array, time: Array) -> Array:
    bcs = model.bcs
    rel = time / model.total_time
    r = jnp.zeros((3, model.num_nodes), model.dtype)
    for c, shape in enumerate(bcs.force_shapes):
        r = r + load_amplitude(shape, rel) * bcs.force[c]
    for c, shape in enumerate(bcs.gravity_shapes):
        r = r + load_amplitude(shape, rel) * bcs.gravity[c][:, None] * (bcs.gravity_mask[c] * mass)[None]
    return r


def _prescribed_t(model: TLEDModel, time: Array) -> Array:
    bcs = model.bcs
    rel = time / model.total_time
    d = jnp.zeros((3, model.num_nodes), model.dtype)
    for c, shape in enumerate(bcs.disp_shapes):
        d = d + load_amplitude(shape, rel) * bcs.disp[c]
    return d


@eqx.filter_jit
def _simulate(model: TLEDModel, n_steps: int, save_every: int, u0: Array | None):
    dt = model.dt
    mass = lumped_mass(model)
    kernel = ElementKernel.of(model)
    prescribed = model.bcs.prescribed
    zero = jnp.zeros((3, model.num_nodes), model.dtype)

    def force(u, aux, n):
        # R^n uses the amplitude at nΔt, except R⁰ = 0 (NiftySim's one-step lag).
        r = jnp.where(n > 0, _external_force_t(model, mass, n * dt), zero)
        return r - kernel_force(kernel, u)[0], aux

    def constrain(u_next, n):
        return jnp.where(prescribed, _prescribed_t(model, (n + 1) * dt), u_next)

    init, step = central_difference(force, mass, model.damping, dt, constrain=constrain)
    n_frames, rest = divmod(n_steps, save_every)
    state = init(zero if u0 is None else jnp.asarray(u0, model.dtype).T)
    state, saved = rollout(step, state, n_frames, save_every, lambda s, k: s.u.T, extra_steps=rest)
    steps = (jnp.arange(n_frames, dtype=jnp.int32) + 1) * save_every
    return Trajectory(
        u=saved,
        steps=steps,
        time=steps.astype(model.dtype) * dt,
        u_final=state.u.T,
        first_nonfinite_step=state.bad,
    )


def simulate_model(
    model: TLEDModel,
    n_steps: int | None = None,
    *,
    save_every: int | None = None,
    u0: Float[ArrayLike, "N 3"] | None = None,
    check_finite: bool = True,
) -> Trajectory:
    """Run the explicit dynamics from rest (jit-compiled; recompiles per ``n_steps``/``save_every``).

    Args:
        model: the model.
        n_steps: number of updates; default NiftySim's ``int(T/Δt + 0.5) + 1``.
        save_every: keep the displacement every this many updates (default: only the final state is
            kept, as one frame). Memory is proportional to the number of saved frames only.
        u0: initial displacement (N, 3), at rest (default: zero).
        check_finite: raise :class:`SimulationError` if any update produced NaN/inf (skipped
            automatically under a JAX transformation, where the index is still returned).

    Returns:
        A :class:`Trajectory`.
    """
    if n_steps is None:
        n_steps = niftysim_num_updates(model.total_time, model.dt)
    n_steps = int(n_steps)
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    save_every = n_steps if save_every is None else int(save_every)
    if not 1 <= save_every <= n_steps:
        raise ValueError(f"save_every must be in [1, n_steps={n_steps}], got {save_every}")
    if u0 is not None and jnp.shape(u0) != (model.num_nodes, 3):
        raise ValueError(f"u0 must have shape ({model.num_nodes}, 3), got {jnp.shape(u0)}")
    traj = _simulate(model, n_steps, save_every, u0)
    if check_finite:
        try:
            bad = int(traj.first_nonfinite_step)
        except jax.errors.ConcretizationTypeError:  # under jvp/vmap/jit: the caller checks
            bad = -1
        if bad >= 0:
            raise SimulationError(
                f"the simulation produced NaN/inf at update {bad} (t = {(bad + 1) * model.dt:.6g} s): "
                "the time step is too large for this mesh/material, or the loads invert an element"
            )
    return traj
