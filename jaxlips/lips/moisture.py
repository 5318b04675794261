"""Moisture of the saliva layer and the stickiness it gives (Leach & Maddock 2019, ``PAPER.md``).

Moisture per saliva element decreases linearly by evaporation,

    M(t) = M₀ − φ t   while positive, 0 after,

with φ the evaporation rate (moisture units per second; the paper derives it from the Hertz–Knudsen
relation at constant pressure, temperature and air speed, so it is a constant). For gradients the
clamp at 0 is smooth, ``w · softplus((M₀ − φ t)/w)`` with a small width ``w`` (default 1 % of the
critical moisture): it differs from the exact ramp by less than ``w · 2⁻⁽ᴹ/ʷ⁾/ln 2`` (≈ 0 at the
paper's M = 100), and ``hard=True`` (or ``w = 0``) gives the exact ``max(M₀ − φ t, 0)``.

Stickiness (our choice; the paper only says drying concentrates the saliva until a critical
moisture, then the lips dry out): with r = M/M_c,

    s = r                 for r ≤ 1 (drier than critical: stickiness falls linearly to 0 as M → 0),
    s = r · exp(1 − r)    for r > 1 (wetter than critical: diluted saliva, slowly less sticky),

which peaks at exactly 1 at ``M = M_c``. The peak is a kink: stickiness starts to fall at once when
moisture drops below critical, so with the paper's M₀ = M_c an evaporation rate φ changes the
breaking threshold at first order, ∂s/∂φ = −t/M_c, and can be told apart from the glue strength by
the timing of the breaks. (A peak with zero slope, e.g. r·exp(1 − r) on both sides, makes the effect of
φ second order in t and φ practically unidentifiable from a mouth that opens within a second.) The
kink is met only at t = 0 (M(0) = M₀ = M_c) or at φ = 0 exactly; fits work with log φ. With the
paper's defaults (M₀ = M_c = 100, φ = 0) s ≡ 1.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

__all__ = ["Moisture", "moisture_at", "stickiness", "DEFAULT_INITIAL_MOISTURE", "DEFAULT_CRITICAL_MOISTURE"]

DEFAULT_INITIAL_MOISTURE = 100.0
DEFAULT_CRITICAL_MOISTURE = 100.0


class Moisture(eqx.Module):
    """Moisture model parameters (all array leaves, so ``jax.jvp`` flows through them).

    Attributes:
        initial: M₀, scalar or (S,) per saliva element.
        critical: M_c, where stickiness peaks (scalar).
        evaporation_rate: φ ≥ 0 (1/s in moisture units), scalar or (S,).
        width: smoothing width w of the clamp at 0 (moisture units); 0 → exact clamp.
    """

    initial: Array
    critical: Array
    evaporation_rate: Array
    width: Array

    @staticmethod
    def make(
        initial: ArrayLike = DEFAULT_INITIAL_MOISTURE,
        critical: ArrayLike = DEFAULT_CRITICAL_MOISTURE,
        evaporation_rate: ArrayLike = 0.0,
        width: ArrayLike | None = None,
        dtype=jnp.float32,
    ) -> "Moisture":
        if width is None:
            width = 0.01 * jnp.asarray(critical)
        f = lambda a: jnp.asarray(a, dtype)  # noqa: E731
        return Moisture(f(initial), f(critical), f(evaporation_rate), f(width))

    def at(self, t: ArrayLike, *, hard: bool = False) -> Array:
        return moisture_at(self, t, hard=hard)

    def stickiness_at(self, t: ArrayLike, *, hard: bool = False) -> Array:
        return stickiness(self.at(t, hard=hard), self.critical)


def moisture_at(m: Moisture, t: ArrayLike, *, hard: bool = False) -> Array:
    """M(t) = max(M₀ − φ t, 0), exact when ``hard`` else softly clamped (see the module doc)."""
    raw = m.initial - m.evaporation_rate * t
    if hard:
        return jnp.maximum(raw, 0.0)
    w = m.width
    safe_w = jnp.where(w > 0, w, 1.0)
    soft = safe_w * jax.nn.softplus(raw / safe_w)
    return jnp.where(w > 0, soft, jnp.maximum(raw, 0.0))


def stickiness(moisture: ArrayLike, critical: ArrayLike) -> Array:
    """s(M) = M/M_c below M_c, (M/M_c) exp(1 − M/M_c) above: 1 at M_c, 0 at M = 0 (module doc)."""
    r = jnp.asarray(moisture) / critical
    wet = r > 1.0
    r_wet = jnp.where(wet, r, 1.0)  # double-where: no stray gradient from the unused branch
    return jnp.where(wet, r_wet * jnp.exp(1.0 - r_wet), r)
