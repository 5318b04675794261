"""Linear vector muscles (Leach & Maddock 2018/2019; ``shared/docs/PAPER.md`` §1, §4).

A muscle is a cylinder from its *origin* (fixed end, on bone) to its *insertion* (in the lip), with
a radius. Every node inside the cylinder receives a force along the axis, insertion → origin (the
muscle contracts), proportional to its lumped nodal mass:

    f_i(t) = gain · a(t) · w_i · m_i · (origin − insertion)/‖origin − insertion‖

so ``gain`` is an acceleration (m/s²). The weight w_i is 1 inside the cylinder and 0 outside, with
a smooth radial edge: ``w = smoothstep((r − ρ_i)/(edge · r))`` clipped to [0, 1] (ρ_i the node's
distance from the axis, edge 0.2 by default), and 0 beyond either end cap. Weights are computed
once on the reference configuration.

Activation ``a(t)`` (:mod:`jaxlips.lips.activation`): by default a smooth ramp, smoothstep 3x² − 2x³ of
x = (t − onset)/rise clipped to [0, 1] (C¹, 0 before the onset, 1 after onset + rise: the presets);
with a ``curve`` (a table or a spline of a(t) ≥ 0 over the clip) ``a(t) = curve(t − onset)``, so the
muscles pull and release as speech does.

The default set (:func:`default_muscles`) is two symmetric pairs: levator labii superioris
(lifts the upper lip) and depressor labii inferioris (lowers the lower lip), placed at x = ±8 mm (radius 14 mm: they overlap over |x| < 6 mm), so the pull peaks at the centre of the mouth.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from jaxlips.lips.activation import ActivationCurve, ramp

__all__ = [
    "Muscle",
    "MuscleSet",
    "activation",
    "muscle_weights",
    "default_muscles",
    "DEFAULT_MUSCLE_GAIN",
    "DEFAULT_ONSET",
    "DEFAULT_RISE",
]

#: Default gain (m/s²): nonsticky opens to ~0.25 of the mouth width by 0.3 s (see :mod:`jaxlips.lips.scene`).
DEFAULT_MUSCLE_GAIN = 80.0
DEFAULT_ONSET = 0.0
DEFAULT_RISE = 0.25


@dataclass(frozen=True)
class Muscle:
    """Geometry of one linear muscle (m). ``name`` for reports."""

    name: str
    origin: tuple[float, float, float]
    insertion: tuple[float, float, float]
    radius: float
    gain: float = 1.0  # relative gain of this muscle (times the set's gain)


class MuscleSet(eqx.Module):
    """Muscles as arrays (K muscles, N nodes).

    Attributes:
        weights: (K, N) node weights in [0, 1].
        directions: (K, 3) unit axes, insertion → origin.
        relative_gain: (K,) per-muscle factors.
        gain: overall gain (m/s²), an array leaf (fit it).
        onset: the activation's time shift (s): the ramp's start, or the curve's shift.
        rise: the ramp's duration (s; unused with a curve).
        names: muscle names (static).
        curve: an :class:`~jaxlips.lips.activation.ActivationCurve`, or None for the ramp.
    """

    weights: Array
    directions: Array
    relative_gain: Array
    gain: Array
    onset: Array
    rise: Array
    names: tuple[str, ...] = eqx.field(static=True)
    curve: ActivationCurve | None = None

    def activation(self, t: ArrayLike) -> Array:
        """a(t) at clip time t (s): the ramp, or ``curve(t − onset)``."""
        if self.curve is None:
            return ramp(t, self.onset, self.rise)
        return self.curve(jnp.asarray(t) - self.onset)

    def with_curve(self, curve: ActivationCurve | None) -> "MuscleSet":
        """The same muscles driven by ``curve`` (None: the ramp)."""
        return dataclasses.replace(self, curve=curve)

    def force_pattern(self, mass: Array) -> Array:
        """(3, N) force at full activation: Σ_k gain g_k w_k m d_k."""
        out = []
        for j in range(3):
            acc = jnp.zeros_like(mass)
            for k in range(self.weights.shape[0]):
                acc = acc + (self.relative_gain[k] * self.directions[k, j]) * self.weights[k]
            out.append(self.gain * acc * mass)
        return jnp.stack(out)


#: the ramp a(t) of the presets (:func:`jaxlips.lips.activation.ramp`)
activation = ramp


def muscle_weights(nodes: np.ndarray, muscle: Muscle, edge: float = 0.2) -> np.ndarray:
    """(N,) weights of the nodes inside the muscle's cylinder (see the module doc)."""
    o = np.asarray(muscle.origin, float)
    ins = np.asarray(muscle.insertion, float)
    axis = o - ins
    length = np.linalg.norm(axis)
    if not length > 0:
        raise ValueError(f"muscle {muscle.name!r}: origin and insertion coincide")
    axis = axis / length
    rel = np.asarray(nodes, float) - ins
    s = rel @ axis
    rho = np.linalg.norm(rel - s[:, None] * axis, axis=1)
    x = np.clip((muscle.radius - rho) / (edge * muscle.radius), 0.0, 1.0)
    w = x * x * (3 - 2 * x)
    return np.where((s >= 0) & (s <= length), w, 0.0)


def default_muscle_geometry(mesh) -> list[Muscle]:
    """Levator labii superioris and depressor labii inferioris pairs for a :class:`~jaxlips.lips.mesh.LipMesh`.

    Each is a cylinder of radius 14 mm whose axis runs along y at x = ±8 mm, z = 0.75·depth, from the
    inner lip face (insertion, y = ±t/2) outward to 16 mm from the mouth line (origin): the cylinder
    covers the central lips and the skin above/below them. The fixed posterior surface and border
    nodes inside receive forces too but do not move.
    """
    t = mesh.saliva_thickness
    z = 0.75 * mesh.depth
    x0, reach, r = 8e-3, 16e-3, 14e-3
    out = []
    for side, sx in (("left", -1.0), ("right", 1.0)):
        out.append(Muscle(f"levator_labii_superioris_{side}", (sx * x0, reach, z), (sx * x0, t / 2, z), r))
        out.append(Muscle(f"depressor_labii_inferioris_{side}", (sx * x0, -reach, z), (sx * x0, -t / 2, z), r))
    return out


def default_muscles(
    mesh,
    gain: float = DEFAULT_MUSCLE_GAIN,
    onset: float = DEFAULT_ONSET,
    rise: float = DEFAULT_RISE,
    muscles: list[Muscle] | None = None,
    dtype=jnp.float32,
    curve: ActivationCurve | None = None,
) -> MuscleSet:
    """A :class:`MuscleSet` from ``muscles`` (default :func:`default_muscle_geometry`) on ``mesh``.

    Only nodes of the lip on the muscle's side of the slit are loaded (a levator does not pull the
    lower lip even where the cylinder touches it).
    """
    muscles = default_muscle_geometry(mesh) if muscles is None else list(muscles)
    if not muscles:
        raise ValueError("at least one muscle is needed")
    w, d = [], []
    y = mesh.nodes[:, 1]
    for m in muscles:
        wk = muscle_weights(mesh.nodes, m)
        ax = np.asarray(m.origin, float) - np.asarray(m.insertion, float)
        ax /= np.linalg.norm(ax)
        side = np.sign(m.insertion[1]) if m.insertion[1] != 0 else 0.0
        if side != 0:
            wk = np.where(np.sign(y) == side, wk, 0.0)
        w.append(wk)
        d.append(ax)
    f = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    return MuscleSet(
        weights=f(np.stack(w)),
        directions=f(np.stack(d)),
        relative_gain=f([m.gain for m in muscles]),
        gain=f(gain),
        onset=f(onset),
        rise=f(rise),
        names=tuple(m.name for m in muscles),
        curve=curve,
    )
