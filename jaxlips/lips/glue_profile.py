"""Which part of the lips sticks: a glue profile g(x) along the mouth line.

x ∈ [−1, 1] is the position along the mouth line over half the mouth width, corner to corner
(``LipMesh.saliva_position``: each saliva element's centre). The glue of element e is
``g_e = glue_strength · p(x_e)`` with a relative profile p whose mean over the glued elements is 1,
so ``glue_strength`` keeps its meaning (the mean glue of the glued part) and a profile that is flat
gives today's uniform glue.

Two ways in:

* **A table** ``x, g`` (:func:`profile_glue`, ``jaxlips simulate … --glue-profile profile.csv``):
  g linear in between the rows, constant beyond the first and last; the scene's glue strength
  becomes the table's mean over the glued elements and its pattern ``g / mean``.
* **Fitted** (:class:`GlueProfile`, ``jaxlips fit … --glue-profile N``): ``p ∝ exp(B c)`` with N
  uniform cubic B-splines B on [−1, 1] (knot spacing 2/(N − 1), the first and last centred on the
  corners) and coefficients c in log space (any sign). Why B-splines: they sum to one, so c = 0 (or
  any constant c) is exactly the flat profile, each coefficient moves the glue only within two knot
  spacings of its centre (a bump where the lips stick harder is one or two coefficients), and the
  profile is C² in x. The exponential keeps the glue positive; the normalisation removes the
  constant part of c, which :func:`profile_penalty` pins with a gauge row ``mean(c) = 0`` next to the
  roughness rows ω·Δ²c (:data:`PROFILE_SMOOTHNESS`). ``symmetric`` ties left and right: the basis
  has 2N − 1 splines and coefficient k drives the pair at ±k spacings from the centre.

Elements whose pattern is 0 (no saliva there: the corners beyond the glued part) stay unglued.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxlips.io.columns import checked_table, read_columns_csv
from jaxlips.lips.activation import bspline_basis, second_differences

__all__ = ["GlueProfile", "profile_basis", "profile_glue", "profile_penalty", "profile_penalty_rows",
           "read_glue_profile_csv", "PROFILE_SMOOTHNESS", "PROFILE_GRID"]

#: ω of the profile's roughness rows ω·(c_{k−1} − 2c_k + c_{k+1}) in a fit (log-glue units per row):
#: a Δ²c of 0.1 (a bump of ~10 % over two spacings) costs as much as a 0.5 % misfit of one metric on
#: 4 frames; tests/lips/test_glue_profile.py checks that a flat clip fits flat with it.
PROFILE_SMOOTHNESS = 0.05
#: the points at which ``params.json`` reports a fitted profile (x from −1 to 1)
PROFILE_GRID = 41


def profile_basis(x: ArrayLike, n: int, *, span: tuple[float, float] = (-1.0, 1.0),
                  symmetric: bool = False) -> np.ndarray:
    """(len(x), n) the profile's basis at positions x (see the module doc): uniform cubic B-splines
    centred from ``span[0]`` to ``span[1]`` (the glued part of the mouth line), each row divided by
    its sum so that they sum to exactly one (a constant c is the flat profile, also near the ends);
    x outside the span is taken at its nearer end."""
    x = np.asarray(x, np.float64).reshape(-1)
    if (n < 2 and not symmetric) or n < 1:
        raise ValueError(f"a glue profile needs at least 2 coefficients (1 if symmetric), got {n}")
    lo, hi = float(span[0]), float(span[1])
    if not (-1.0 - 1e-9 <= lo < hi <= 1.0 + 1e-9):
        raise ValueError(f"the profile's span must be an interval within [-1, 1], got {span}")
    if symmetric:
        lo, hi = -max(abs(lo), abs(hi)), max(abs(lo), abs(hi))
    m = 2 * n - 1 if symmetric else n
    spacing = (hi - lo) / (m - 1) if m > 1 else hi - lo
    centres = lo + spacing * np.arange(m)
    xc = np.clip(x, lo, hi)
    full = np.asarray(bspline_basis((xc[:, None] - centres[None]) / spacing), np.float64)  # (S, m)
    full = full / full.sum(1, keepdims=True)
    if not symmetric:
        return full
    mid = n - 1
    cols = [full[:, mid]] + [full[:, mid + k] + full[:, mid - k] for k in range(1, n)]
    return np.stack(cols, axis=1)


class GlueProfile(eqx.Module):
    """A fitted glue profile (see the module doc): ``basis`` (S, N) at the saliva elements,
    ``coefficients`` (N,) in log space, ``glued`` (S,) 1 where the element is glued, else 0."""

    basis: Float[Array, "S N"]
    coefficients: Float[Array, " N"]
    glued: Float[Array, " S"]
    span: tuple[float, float] = eqx.field(static=True, default=(-1.0, 1.0))
    symmetric: bool = eqx.field(static=True, default=False)

    @staticmethod
    def flat(mesh, n: int, *, glued: ArrayLike | None = None, symmetric: bool = False,
             dtype=jnp.float32) -> "GlueProfile":
        """The flat profile (c = 0) with n coefficients over the glued part of ``mesh``'s mouth line
        (the span of the glued elements' centres); ``glued``: (S,) where the glue is (default: everywhere)."""
        x = np.asarray(mesh.saliva_position, np.float64)
        mask = np.ones(len(x)) if glued is None else (np.asarray(glued, np.float64) > 0).astype(np.float64)
        if not mask.any():
            raise ValueError("a glue profile needs glued saliva elements")
        span = (float(x[mask > 0].min()), float(x[mask > 0].max()))
        basis = profile_basis(x, n, span=span, symmetric=symmetric)
        return GlueProfile(jnp.asarray(basis, dtype), jnp.zeros(n, dtype), jnp.asarray(mask, dtype), span, symmetric)

    def at(self, x: ArrayLike) -> Array:
        """p at positions x ∈ [−1, 1] (outside the glued span: the value at its nearer end)."""
        n = self.coefficients.shape[0]
        return self.relative(profile_basis(x, n, span=self.span, symmetric=self.symmetric))

    def relative(self, basis: ArrayLike | None = None) -> Array:
        """p: the relative glue, mean 1 over the glued elements; at the scene's elements, or at the
        rows of another ``basis`` (e.g. :func:`profile_basis` on a grid: the normalisation stays the
        elements')."""
        e = jnp.exp(self.basis @ self.coefficients) * self.glued
        mean = jnp.sum(e) / jnp.maximum(jnp.sum(self.glued), 1.0)
        if basis is None:
            return e / mean
        return jnp.exp(jnp.asarray(basis, self.coefficients.dtype) @ self.coefficients) / mean


def profile_penalty_rows(n: int) -> int:
    """How many rows :func:`profile_penalty` gives for n coefficients."""
    return (n - 2 if n >= 3 else 0) + 1


def profile_penalty(coefficients: Float[Array, " N"], smoothness: float = PROFILE_SMOOTHNESS) -> Array:
    """The profile's prior rows: ω·Δ²c (N − 2 rows; none below 3 coefficients) and the gauge
    ``mean(c)`` (one row: the normalisation makes a constant in c invisible)."""
    c = jnp.asarray(coefficients)
    rows = [jnp.reshape(jnp.mean(c), (1,))]
    if c.shape[0] >= 3:
        rows.insert(0, smoothness * second_differences(c))
    return jnp.concatenate(rows)


def profile_glue(mesh, x: ArrayLike, g: ArrayLike, *, glued: ArrayLike | None = None) -> tuple[float, np.ndarray]:
    """A tabulated profile ``x, g`` on ``mesh``'s saliva elements -> (glue_strength, pattern (S,)):
    the strength the mean of g over the glued elements, the pattern g / strength (0 off the glued
    elements). Raises ValueError on a table that is not a profile."""
    x, g = checked_table(x, g, what="a glue profile", names=("x", "g"))
    if x[0] < -1 - 1e-9 or x[-1] > 1 + 1e-9:
        raise ValueError(f"glue profile x must lie in [-1, 1] (corner to corner), got {x[0]:g} to {x[-1]:g}")
    pos = np.asarray(mesh.saliva_position, np.float64)
    mask = np.ones(len(pos), bool) if glued is None else np.asarray(glued) > 0
    ge = np.interp(pos, x, g) * mask
    strength = float(ge[mask].mean()) if mask.any() else 0.0
    if strength <= 0:
        raise ValueError("the glue profile is 0 on every glued element (use the nonsticky scenario for no glue)")
    return strength, ge / strength


def read_glue_profile_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """``x,g`` rows from a CSV file (an optional header line; comments with ``#``) -> (x, g).
    Raises ValueError with the file's name on anything else."""
    return read_columns_csv(path, ("x", "g"))
