"""The one time integrator: mass-damped central differences, defined once as ``init``/``step``.

With lumped masses m, mass-proportional damping α and step Δt (``shared/docs/TLED.md``)::

    u⁺ = A (R − F) + B u + C u⁻,   A = 1 / (m/Δt² + α m/(2Δt)),  B = 2 m A/Δt²,  C = α m A/(2Δt) − B/2

:func:`central_difference` builds the pair (jax-md's ``init_fn``/``apply_fn`` pattern) from a
``force`` function that a model supplies: the NiftySim models give R(t) − F(u)
(:mod:`jaxlips.fem.dynamics`); the lip scene gives the muscles' pull minus the damage-scaled
internal force and carries the saliva damage in ``aux`` (:mod:`jaxlips.lips.simulate`).
:func:`rollout` runs the steps with ``lax.scan`` and keeps one output per frame, so memory grows
with the saved frames only and forward-mode derivatives (``jax.jvp``) cost a constant multiple of a
run. Displacements are component-first, ``(3, N)``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array

__all__ = ["DynamicsState", "central_difference", "central_difference_coefficients", "rollout"]


class DynamicsState(NamedTuple):
    """The integrator's carry.

    Attributes:
        u: (3, N) displacement at step n (m). u_prev: (3, N) at step n − 1.
        aux: whatever the model carries from step to step (the lip scene: damage and peak stretch).
        bad: index of the first step whose update was not finite, or −1.
    """

    u: Array
    u_prev: Array
    aux: Any
    bad: Array


def central_difference_coefficients(mass: Array, damping: Array, dt: float) -> tuple[Array, Array, Array]:
    """A, B, C of u⁺ = A (R − F) + B u + C u⁻ for lumped ``mass`` (N,) and mass damping α (1/s)."""
    a = 1.0 / (mass / dt**2 + damping * mass / (2.0 * dt))
    b = 2.0 * mass * a / dt**2
    c = damping * mass * a / (2.0 * dt) - b / 2.0
    return a, b, c


def central_difference(
    force: Callable[[Array, Any, Array], tuple[Array, Any]],
    mass: Array,
    damping: Array,
    dt: float,
    *,
    correct: Callable[[Array, DynamicsState, Array], Array] | None = None,
    constrain: Callable[[Array, Array], Array] | None = None,
) -> tuple[Callable[..., DynamicsState], Callable[[DynamicsState, Array], DynamicsState]]:
    """The central-difference integrator as ``(init, step)``.

    Args:
        force: ``force(u, aux, n) -> (net force R − F (3, N), aux at step n + 1)`` at step n.
        mass: (N,) lumped masses (kg). damping: mass damping α (1/s). dt: step (s).
        correct: ``correct(u_next, state, A) -> u_next``, applied to the lumped update (e.g. the
            lip scene's slit pairs, whose added inertia is a 2×2 block per pair).
        constrain: ``constrain(u_next, n) -> u_next``: prescribed displacements at step n + 1.

    Returns:
        ``init(u0, aux=None) -> DynamicsState`` (at rest: u⁻ = u0) and the pure
        ``step(state, n) -> state``.
    """
    a, b, c = central_difference_coefficients(mass, damping, dt)

    def init(u0: Array, aux: Any = None) -> DynamicsState:
        return DynamicsState(u0, u0, aux, jnp.asarray(-1, jnp.int32))

    def step(state: DynamicsState, n: Array) -> DynamicsState:
        f, aux = force(state.u, state.aux, n)
        u_next = a * f + b * state.u + c * state.u_prev
        if correct is not None:
            u_next = correct(u_next, state, a)
        if constrain is not None:
            u_next = constrain(u_next, n)
        bad = jnp.where((state.bad < 0) & ~jnp.all(jnp.isfinite(u_next)), n.astype(jnp.int32), state.bad)
        return DynamicsState(u_next, state.u, aux, bad)

    return init, step


def rollout(
    step: Callable[[DynamicsState, Array], DynamicsState],
    state: DynamicsState,
    n_frames: int,
    steps_per_frame: int,
    save: Callable[[DynamicsState, Array], Any],
    *,
    extra_steps: int = 0,
    first_frame: Array | int = 0,
) -> tuple[DynamicsState, Any]:
    """Run ``n_frames · steps_per_frame (+ extra_steps)`` steps from ``state``, frames numbered from
    ``first_frame`` (an int or a traced int32: a run continued in parts, one compiled program for
    every part) and steps from ``first_frame · steps_per_frame``.

    ``save(state, k)`` gives frame k's output after its last step (stacked over frames, a leading
    axis F). ``extra_steps`` more steps run after the last frame, unsaved. Progress is the caller's
    to report, between parts (:func:`jaxlips.lips.simulate.simulate`): a report from inside the
    program (a host callback) would keep JAX's persistent compilation cache from storing it.
    Returns (final state, saved outputs).
    """

    def frame(s: DynamicsState, k):
        s, _ = jax.lax.scan(lambda c, n: (step(c, n), None), s, k * steps_per_frame + jnp.arange(steps_per_frame, dtype=jnp.int32))
        return s, save(s, k)

    frames = jnp.asarray(first_frame, jnp.int32) + jnp.arange(n_frames, dtype=jnp.int32)
    state, saved = jax.lax.scan(frame, state, frames)
    if extra_steps:
        first = (jnp.asarray(first_frame, jnp.int32) + n_frames) * steps_per_frame
        state, _ = jax.lax.scan(lambda c, n: (step(c, n), None), state, first + jnp.arange(extra_steps, dtype=jnp.int32))
    return state, saved
