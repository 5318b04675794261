"""Load curves and boundary conditions with NiftySim's conventions.

A load curve maps relative time t/T to an amplitude. Within update n (0-based) NiftySim uses the
amplitude at (n+1)Δt for prescribed displacements and at nΔt for nodal forces and gravity (one step
of lag on its CPU path, with R⁰ = 0); ``shared/docs/TLED.md`` gives the details.
"""

from __future__ import annotations

import enum

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

__all__ = ["LoadShape", "load_amplitude"]

_PI_NIFTYSIM = 3.14159  # NiftySim writes π this way in HILLY


class LoadShape(enum.IntEnum):
    """NiftySim's load shapes of relative time t = time / TotalTime."""

    POLY345 = 0  # 10t³ − 15t⁴ + 6t⁵ (smooth start and end)
    RAMP = 1  # t
    STEP = 2  # 1
    HILLY = 3  # t · exp(cos(4πt) − 1)
    RAMPHOLD = 4  # t/0.1 below t = 0.1, then 1

    @classmethod
    def parse(cls, name: str) -> "LoadShape":
        try:
            return cls[name.strip().upper()]
        except KeyError:
            raise ValueError(
                f"unknown LoadShape {name!r}; supported: {', '.join(s.name for s in cls)}"
            ) from None


def load_amplitude(shape: int | LoadShape, t: Float[ArrayLike, "*b"]) -> Float[Array, "*b"]:
    """Amplitude of ``shape`` at relative time ``t`` (not clamped: NiftySim evaluates t slightly > 1
    in its last update). ``shape`` must be a static Python int."""
    t = jnp.asarray(t)
    shape = LoadShape(int(shape))
    if shape is LoadShape.POLY345:
        return t**3 * (10.0 - 15.0 * t + 6.0 * t * t)
    if shape is LoadShape.RAMP:
        return t
    if shape is LoadShape.STEP:
        return jnp.ones_like(t)
    if shape is LoadShape.HILLY:
        return t * jnp.exp(jnp.cos(4.0 * _PI_NIFTYSIM * t) - 1.0)
    return jnp.where(t < 0.1, t / 0.1, jnp.ones_like(t))
