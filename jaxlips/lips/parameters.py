"""What can be changed (and fitted) in a lip scene: one pytree of physical values.

:class:`LipParameters` holds one field per parameter, in SI units. A field left ``None`` means "the
scene's own value", so a pytree with some fields set is also the set of unknowns of a fit (None is a
pytree node without leaves: optimistix, ``jax.jvp`` and ``vmap`` see only the set fields).
:func:`apply_parameters` maps the values onto a :class:`~jaxlips.lips.scene.Scene` and
:func:`scene_parameters` reads them back; both go through each field's ``where`` in the scene.

Adding a parameter is one field here, declared with :func:`parameter` (where it lives in the scene,
its unit, whether it is positive, so fitted as its logarithm, and a line of help).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import ArrayLike

__all__ = ["LipParameters", "ParameterInfo", "parameter", "apply_parameters", "scene_parameters", "PARAMETER_INFO"]


@dataclasses.dataclass(frozen=True)
class ParameterInfo:
    """How a parameter is found in a scene (``where(scene)``), its unit, whether it is positive
    (fitted as its logarithm) and a one-line description."""

    name: str
    where: Callable
    unit: str
    positive: bool
    help: str


def parameter(where: Callable, *, unit: str, positive: bool, help: str):
    """A :class:`LipParameters` field (default None), with its :class:`ParameterInfo` as metadata."""
    return eqx.field(default=None, metadata={"where": where, "unit": unit, "positive": positive, "help": help})


class LipParameters(eqx.Module):
    """Physical parameters of a lip scene (None: the scene's value). Scalars, or arrays of the shape
    the scene holds (e.g. (S,) per saliva element for the moisture)."""

    glue_strength: ArrayLike | None = parameter(
        lambda s: s.glue_strength, unit="", positive=True,
        help="glue strength g of the base saliva layer (the glue field is g times the scene's glue pattern)")
    evaporation_rate: ArrayLike | None = parameter(
        lambda s: s.moisture.evaporation_rate, unit="1/s", positive=True,
        help="moisture loss φ in M(t) = M0 − φ t (moisture units per second)")
    onset: ArrayLike | None = parameter(
        lambda s: s.muscles.onset, unit="s", positive=False,
        help="time the muscles start to pull, after the first frame")
    muscle_gain: ArrayLike | None = parameter(
        lambda s: s.muscles.gain, unit="m/s^2", positive=True, help="muscle force per unit nodal mass")
    lambda_max: ArrayLike | None = parameter(
        lambda s: s.lambda_max, unit="", positive=True, help="breaking stretch λ_max of fully glued, moist saliva")
    initial_moisture: ArrayLike | None = parameter(
        lambda s: s.moisture.initial, unit="moisture", positive=True, help="saliva moisture M0 at t = 0")
    tau: ArrayLike | None = parameter(
        lambda s: s.tau, unit="", positive=True, help="damage temperature τ of the smooth breaking (stretch units)")

    def names(self) -> tuple[str, ...]:
        """The fields that are set, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(self) if getattr(self, f.name) is not None)

    def values(self) -> dict[str, float]:
        """The set fields as Python floats (scalars only)."""
        return {n: float(getattr(self, n)) for n in self.names()}

    def unconstrained(self) -> "LipParameters":
        """The same parameters in an unconstrained space: log of the positive ones, the others as
        they are (a fit's unknowns; traceable)."""
        return LipParameters(**{n: (jnp.log(v) if PARAMETER_INFO[n].positive else v)
                                for n, v in ((n, getattr(self, n)) for n in self.names())})

    def constrained(self) -> "LipParameters":
        """The inverse of :meth:`unconstrained`: exp of the positive ones (traceable)."""
        return LipParameters(**{n: (jnp.exp(v) if PARAMETER_INFO[n].positive else v)
                                for n, v in ((n, getattr(self, n)) for n in self.names())})


#: Every parameter's :class:`ParameterInfo`, by name, in declaration order.
PARAMETER_INFO: dict[str, ParameterInfo] = {
    f.name: ParameterInfo(f.name, f.metadata["where"], f.metadata["unit"], f.metadata["positive"], f.metadata["help"])
    for f in dataclasses.fields(LipParameters)
}


def apply_parameters(scene, params: LipParameters):
    """``scene`` with every set field of ``params`` in its place (traceable: jvp/vmap flow through)."""
    out = scene
    for name in params.names():
        where = PARAMETER_INFO[name].where
        old = where(out)
        new = jnp.broadcast_to(jnp.asarray(getattr(params, name), old.dtype), jnp.shape(old))
        out = eqx.tree_at(where, out, new)
    return out


def scene_parameters(scene, names: Iterable[str] | None = None) -> LipParameters:
    """The scene's current values of ``names`` (default: all) as a :class:`LipParameters`."""
    names = tuple(PARAMETER_INFO) if names is None else tuple(names)
    unknown = [n for n in names if n not in PARAMETER_INFO]
    if unknown:
        raise ValueError(f"unknown parameter(s) {', '.join(unknown)}: use {', '.join(PARAMETER_INFO)}")
    return LipParameters(**{n: PARAMETER_INFO[n].where(scene) for n in names})
