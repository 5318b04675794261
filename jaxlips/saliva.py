"""Breaking saliva elements (Leach & Maddock 2018/2019; ``shared/docs/PAPER.md`` §1, §4).

The saliva layer is a row of neo-Hookean hexahedra (μ = 7700 Pa, K = 191000 Pa, ρ = 1050 kg/m³)
joining the lips. Each element e breaks under tension across the layer:

* stretch across the layer ``λ = ‖F N‖`` (F the element's deformation gradient at its centre, N the
  unit reference normal of the layer, lower → upper lip);
* threshold ``λ_c = 1 + (λ_max − 1) · g_e · s(M_e(t))`` with g_e the element's glue strength and s
  the stickiness at its moisture (:mod:`jaxlips.moisture`);
* damage d_e ∈ [0, 1], irreversible, scales the element's elastic **and** hourglass forces by
  (1 − d_e); the element and its mass stay (the topology is static under ``jit``).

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

__all__ = [
    "SALIVA_MU",
    "SALIVA_BULK",
    "SALIVA_DENSITY",
    "DEFAULT_TAU",
    "layer_stretch",
    "break_threshold",
    "damage_update",
    "uniform_glue",
    "central_patch_glue",
    "glue_field",
]

SALIVA_MU = 7700.0
SALIVA_BULK = 191000.0
SALIVA_DENSITY = 1050.0

#: Default damage temperature τ (stretch units), chosen for gradient accuracy. See :mod:`jaxlips.scene`.
DEFAULT_TAU = 0.03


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


# ---- glue fields (per saliva element, in the order of ``LipMesh.saliva_elements``)


def uniform_glue(mesh, strength: float = 0.08) -> np.ndarray:
    """Uniform glue g on every saliva element (the paper's single opening: 0.08)."""
    return np.full(len(mesh.saliva_elements), float(strength))


def central_patch_glue(mesh, patch: float = 0.18, base: float = 0.08, patch_width: float = 4e-3) -> np.ndarray:
    """Glue ``base`` everywhere and ``patch`` on the central elements (the paper's double opening:
    0.18 on a central element). The patch is every saliva element whose centre is within
    ``patch_width/2`` (m) of the mouth's mid-line; at least the central column(s) are always included.
    """
    x = np.asarray(mesh.saliva_position) * mesh.mouth_width / 2
    inside = np.abs(x) <= patch_width / 2
    if not inside.any():
        inside = np.isclose(np.abs(x), np.abs(x).min())
    return np.where(inside, float(patch), float(base))


def glue_field(mesh, glue) -> np.ndarray:
    """A per-saliva-element glue array from a number (uniform), ``"uniform"``, ``"central"`` or an array."""
    n = len(mesh.saliva_elements)
    if isinstance(glue, str):
        if glue == "uniform":
            return uniform_glue(mesh)
        if glue == "central":
            return central_patch_glue(mesh)
        raise ValueError(f"glue must be a number, 'uniform', 'central' or an ({n},) array, got {glue!r}")
    arr = np.asarray(glue, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"glue array must have shape ({n},) (one value per saliva element), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError("glue strengths must be finite and non-negative")
    return arr
