"""Muscle activation over time: a(t) ≥ 0 as a table or a smooth spline (units: s, activation 1 = the
muscles' full pull at the set's gain).

Three forms drive :class:`~jaxlips.lips.muscles.MuscleSet` (its ``onset`` shifts each in time,
``a(t − onset)``):

* the presets' one ramp, smoothstep from 0 at the onset to 1 after ``rise`` (:func:`ramp`; no curve);
* ``ActivationCurve.table(t, a)``: rows ``t, a`` linear in between and constant beyond the ends, the
  form of ``jaxlips simulate speech --activation act.csv``;
* ``ActivationCurve.spline(start, spacing, coefficients)``: a uniform cubic B-spline
  ``a(t) = Σ_k c_k B((t − t_k)/h)`` with knots t_k = start + k h. C² in time and ≥ 0 whenever every
  c_k ≥ 0 (a convex combination), so a fit keeps a(t) positive by fitting log c_k; inside
  [t_1, t_{K−2}] the basis sums to 1 (a constant c gives a(t) = c), and it falls to 0 within 2h
  beyond the first and last knots;
* ``ActivationCurve.rectified_spline(start, spacing, values, width)``: ``a(t) = w·softplus(s(t)/w)``
  with s(t) = Σ_k c_k B((t − t_k)/h) the same basis in activation units: ≈ s where s ≫ w, > 0
  everywhere, and ≈ 0 (w·e^(s/w)) where the spline dips below 0, so it falls from a full pull to a
  closed mouth within one knot spacing, as speech does. What a whole-clip fit fits
  (:mod:`fitting.clip`). Why not the others: a B-spline of a itself needs four knots near 0 to hold
  a near 0 (with 5 knots per second a 0.4 s closure of a synthetic clip stayed 0.03 W open: loss 17.5
  at the least-squares spline of the true activation, against 1.6 for this one, w = 0.01), and the
  exponential of a spline (log a) rings by factors of e around a closure (loss 34). Inside
  [t_1, t_{K−2}] only: beyond, s falls to 0 and a to w·ln 2, so its knots must cover the run.

The smoothness penalty of a fit's residual: :func:`second_differences` of the values. The table and
the spline are linear in their values, the rectified spline smooth in them: forward-mode derivatives
w.r.t. the values are exact.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxlips.io.columns import checked_table, read_columns_csv

__all__ = ["ActivationCurve", "ramp", "bspline_basis", "second_differences", "read_activation_csv"]

KINDS = ("linear", "bspline", "rectified")
#: w of the rectified spline (activation units): a = w ln 2 where s = 0, 4.5e-7 where s = −0.1
RECTIFY_WIDTH = 0.01


def ramp(t: ArrayLike, onset: ArrayLike, rise: ArrayLike) -> Array:
    """Smoothstep ramp from 0 at ``onset`` to 1 at ``onset + rise`` (C¹)."""
    x = jnp.clip((jnp.asarray(t) - onset) / rise, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def bspline_basis(x: ArrayLike) -> Array:
    """The cardinal cubic B-spline B(x), support [−2, 2], B(0) = 2/3 (elementwise)."""
    ax = jnp.abs(jnp.asarray(x))
    inner = (4.0 - 6.0 * ax**2 + 3.0 * ax**3) / 6.0
    outer = (2.0 - ax) ** 3 / 6.0
    return jnp.where(ax < 1.0, inner, jnp.where(ax < 2.0, outer, 0.0))


class ActivationCurve(eqx.Module):
    """a(t) from K knots (see the module doc): ``times`` (K,) s, ``values`` (K,) (table values or
    B-spline coefficients, ≥ 0; the rectified spline's values, any sign), ``kind`` ``"linear"``,
    ``"bspline"`` or ``"rectified"``, ``width`` the rectified spline's w (static)."""

    times: Float[Array, " K"]
    values: Float[Array, " K"]
    kind: str = eqx.field(static=True, default="linear")
    width: float = eqx.field(static=True, default=RECTIFY_WIDTH)

    @staticmethod
    def table(times: ArrayLike, values: ArrayLike, dtype=jnp.float32) -> "ActivationCurve":
        """Rows ``t, a``: strictly increasing times (s), finite non-negative activations."""
        t, a = checked_table(times, values, what="activation", names=("times", "values"), x_unit=" s")
        return ActivationCurve(jnp.asarray(t, dtype), jnp.asarray(a, dtype), "linear")

    @staticmethod
    def spline(start: float, spacing: float, coefficients: ArrayLike, dtype=jnp.float32) -> "ActivationCurve":
        """A uniform cubic B-spline with knots ``start + k·spacing`` (s) and coefficients (K,) ≥ 0."""
        c = np.asarray(coefficients, np.float64).reshape(-1)
        if not spacing > 0:
            raise ValueError(f"spline knot spacing must be > 0 s, got {spacing}")
        if c.size < 4 or not np.all(np.isfinite(c)) or np.any(c < 0):
            raise ValueError("a spline activation needs >= 4 finite non-negative coefficients")
        return ActivationCurve(jnp.asarray(start + spacing * np.arange(c.size), dtype), jnp.asarray(c, dtype), "bspline")

    @staticmethod
    def rectified_spline(start: float, spacing: float, values: ArrayLike, width: float = RECTIFY_WIDTH,
                         dtype=jnp.float32) -> "ActivationCurve":
        """a(t) = w·softplus(s/w) of a uniform cubic B-spline s with knots ``start + k·spacing`` (s) and
        values (K,) in activation units (any sign)."""
        c = np.asarray(values, np.float64).reshape(-1)
        if not spacing > 0:
            raise ValueError(f"spline knot spacing must be > 0 s, got {spacing}")
        if not width > 0:
            raise ValueError(f"the rectified spline's width must be > 0, got {width}")
        if c.size < 4 or not np.all(np.isfinite(c)):
            raise ValueError("a rectified spline activation needs >= 4 finite values")
        return ActivationCurve(jnp.asarray(start + spacing * np.arange(c.size), dtype), jnp.asarray(c, dtype),
                               "rectified", float(width))

    @property
    def spacing(self) -> Array:
        """Knot spacing h (s) of a spline (its times are uniform)."""
        return self.times[1] - self.times[0]

    def __call__(self, t: ArrayLike) -> Array:
        """a(t); ``t`` a scalar or an array (elementwise)."""
        t = jnp.asarray(t, self.values.dtype)
        if self.kind == "linear":
            return jnp.interp(t, self.times, self.values)
        x = (t[..., None] - self.times) / self.spacing
        s = jnp.sum(self.values * bspline_basis(x), axis=-1)
        return self.width * jax.nn.softplus(s / self.width) if self.kind == "rectified" else s


def second_differences(values: Float[Array, " K"]) -> Float[Array, " K-2"]:
    """c_{k−1} − 2 c_k + c_{k+1}: a curve's roughness, as residual rows (zero for a straight line)."""
    return values[:-2] - 2.0 * values[1:-1] + values[2:]


def read_activation_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """``t,a`` rows from a CSV file (an optional header line; comments with ``#``) -> (times, values).
    Raises ValueError with the file's name on anything else."""
    return read_columns_csv(path, ("t", "a"))
