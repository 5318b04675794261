"""Breaking saliva elements (Leach & Maddock 2018/2019; ``shared/docs/PAPER.md`` §1, §4).

The saliva layer is a row of neo-Hookean hexahedra (μ = 7700 Pa, K = 191000 Pa, ρ = 1050 kg/m³)
joining the lips. Each element e breaks under tension across the layer:

* stretch across the layer ``λ = ‖F N‖`` (F the element's deformation gradient at its centre, N the
  unit reference normal of the layer, lower → upper lip);
* threshold ``λ_c = 1 + (λ_max − 1) · g_e · s(M_e(t))`` with g_e the element's glue strength and s
  the stickiness at its moisture (:mod:`jaxlips.lips.moisture`);
* damage d_e ∈ [0, 1], irreversible, scales the element's elastic **and** hourglass forces by
  (1 − d_e); the element and its mass stay (the topology is static under ``jit``).

The stretch that breaks the layer is λ low-pass filtered over T_f = 3 ms
(:data:`~jaxlips.lips.constants.BREAK_FILTER_TIME`), λ̄ ← λ̄ + (1 − e^(−Δt/T_f)) (λ − λ̄) each step
(exact for a first-order filter, λ̄ = 1 at rest), below simply "λ": a break develops over a few
milliseconds, it does not record the peak of one step. Why: the raw stretch carries the layer's
thickness vibration (excited by every neighbouring break), which no frame resolves and whose peaks
depend on the time step and the formulation; with the damage ratchet below they decided which column
broke when. Measured (float64, 24 frames, scaled at the default step against the reference at
1e-5 s, ``benchmarks/bench_timestep.py``): on the coarse mesh the smooth ``single``'s width differed
by 0.141 W with the raw stretch, 0.001 W filtered; on the paper mesh (0.85 s of ``single``) the
hard switch's break frames differed by up to 14 frames with 20 pairs of elements breaking in opposite
orders, now by ≤ 1 with none. T_f is long against that vibration (its period is ~1.3 ms at
the coarse mesh's default step, ~0.6 ms on the paper mesh, ≤ 0.1 ms in the reference) and short
against a frame (16.7 ms at 60 fps); 2 ms gave the same agreement on the coarse mesh and a little
less on the paper mesh. ``break_filter_time=0`` (:func:`~jaxlips.lips.scene.make_scene`) is the raw
stretch of each step. The damage computed from the stretch of a step scales the forces of that same
step (:mod:`jaxlips.lips.simulate`).

Damage is a smooth function of the stretch history, ``d ← max(d, D(λ))`` with D the sigmoid
σ((λ − λ_c)/τ) of the stretch excess, shifted and rescaled to be exactly 0 at rest (see
:func:`damage_update`); as D is monotone this is D of the running maximum of λ − λ_c. τ is a
temperature in stretch units. Its zero-temperature limit
(``hard=True`` or τ = 0) is the hard switch d ← max(d, [λ > λ_c]) ∈ {0, 1}. The smooth form keeps the
gradients w.r.t. glue strength, λ_max and evaporation rate exact (a hard flag makes the output a
staircase in the parameters: finite differences and autodiff then disagree).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxlips.lips.constants import GLUE_STRENGTH, PATCH_GLUE_STRENGTH, PATCH_WIDTH

__all__ = ["layer_stretch", "break_threshold", "damage_update", "event_damage_update", "EVENT_WIDTH_MIN", "central_patch", "glue_pattern"]


def layer_stretch(f_def: Array, normal: Array) -> Array:
    """λ = ‖F N‖ per saliva element.

    Args:
        f_def: (3, 3, S) deformation gradients (component-first, element axis last).
        normal: (S, 3) unit reference layer normals.
    """
    sq = None
    for i in range(3):
        fn = f_def[i, 0] * normal[:, 0] + f_def[i, 1] * normal[:, 1] + f_def[i, 2] * normal[:, 2]
        sq = fn * fn if sq is None else sq + fn * fn
    ok = sq > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)  # double-where: safe gradient at 0


def break_threshold(glue: ArrayLike, stick: ArrayLike, lambda_max: ArrayLike) -> Array:
    """λ_c = 1 + (λ_max − 1) · g · s."""
    return 1.0 + (jnp.asarray(lambda_max) - 1.0) * jnp.asarray(glue) * jnp.asarray(stick)


def damage_update(damage: Array, stretch: Array, threshold: Array, tau: ArrayLike, *, hard: bool = False) -> Array:
    """Irreversible damage ``max(d, D(λ))``, or ``max(d, [λ > λ_c])`` when ``hard``.

    ``D(λ) = (σ((λ − λ_c)/τ) − σ₀)/(1 − σ₀)`` clipped to [0, 1], with ``σ₀ = σ((1 − λ_c)/τ)`` its value
    at rest (λ = 1): the sigmoid of the stretch excess, shifted so an unstretched layer has exactly
    no damage even when τ is not small against λ_c − 1. τ → 0 gives the hard switch.
    """
    if hard:
        return jnp.maximum(damage, (stretch > threshold).astype(damage.dtype))
    s = jax.nn.sigmoid((stretch - threshold) / tau)
    s0 = jax.nn.sigmoid((1.0 - threshold) / tau)
    return jnp.maximum(damage, jnp.clip((s - s0) / (1.0 - s0), 0.0, 1.0))


#: The smallest width (stretch units) of :func:`event_damage_update`'s one-step ramp: a floor for an
#: excess that does not grow (float32 resolves ~1e-7 of a stretch near 1).
EVENT_WIDTH_MIN = 1e-6


def event_damage_update(damage: Array, excess: Array, previous_excess: Array) -> Array:
    """The hard switch, differentiable through its break instant: ``max(d, clip(e/w, 0, 1))``.

    ``e = λ − λ_c`` is the stretch excess of this step, ``e_prev`` that of the step before, and
    ``w = e − e_prev`` its growth over the step (at least :data:`EVENT_WIDTH_MIN`). In the step where
    the excess crosses 0, ``e/w`` is the fraction of the step since the crossing (the crossing instant
    interpolated linearly within the step), so the element breaks within that step as the hard
    switch's does, and the damage of that one step moves continuously with the parameters as the
    crossing instant does: its derivative is the derivative of the break instant times the jump
    (the event sensitivity of the hard switch), not the derivative of a smooth law at another,
    softer breaking. Before the crossing the damage is 0, after it 1: the curves are the hard
    switch's (break frames within one frame of it, ``tests/lips/test_saliva_scene.py``).

    Why (measured on the coarse ``single``, glue 0.1, evaporation 60 /s): after the ramp the zipper
    front stalls and the corner columns break as the evaporation lowers their threshold, at frames 25,
    37, 46, 58 for the hard switch; the smooth law (τ = 0.03) damages every column before its
    threshold and broke them at 12, 13, 15, 37, so a fit of a hard-switch video with it was 0.9 in loss
    from the truth and recovered neither parameter; this law breaks them at 25, 38, 46, 58.
    """
    w = jnp.maximum(excess - previous_excess, EVENT_WIDTH_MIN)
    return jnp.maximum(damage, jnp.clip(excess / w, 0.0, 1.0))


# ---- glue fields (per saliva element, in the order of ``LipMesh.saliva_elements``)


def central_patch(mesh, patch_width: float = PATCH_WIDTH) -> np.ndarray:
    """(S,) bool: the saliva elements whose centre is within ``patch_width/2`` (m) of the mouth's
    mid-line (the paper's double opening glues them harder); at least the central column(s)."""
    x = np.asarray(mesh.saliva_position) * mesh.mouth_width / 2
    inside = np.abs(x) <= patch_width / 2
    if not inside.any():
        inside = np.isclose(np.abs(x), np.abs(x).min())
    return inside


def glue_pattern(mesh, pattern="uniform", *, patch_ratio: float = PATCH_GLUE_STRENGTH / GLUE_STRENGTH,
                 patch_width: float = PATCH_WIDTH) -> np.ndarray:
    """The glue field relative to the glue strength, (S,): ``"uniform"`` (1 everywhere),
    ``"central"`` (1, and ``patch_ratio`` on :func:`central_patch`: the paper's 0.18/0.08) or an
    (S,) array of non-negative factors. The scene's glue is ``glue_strength · glue_pattern``."""
    n = len(mesh.saliva_elements)
    if isinstance(pattern, str):
        if pattern == "uniform":
            return np.ones(n)
        if pattern == "central":
            return np.where(central_patch(mesh, patch_width), float(patch_ratio), 1.0)
        raise ValueError(f"glue pattern must be 'uniform', 'central' or an ({n},) array, got {pattern!r}")
    arr = np.asarray(pattern, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"glue pattern must have shape ({n},) (one value per saliva element), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError("glue pattern values must be finite and non-negative")
    return arr
