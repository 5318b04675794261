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

__all__ = ["LipParameters", "ParameterInfo", "parameter", "apply_parameters", "scene_parameters", "flat_names", "is_positive",
           "base_name", "PARAMETER_INFO"]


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
    rise: ArrayLike | None = parameter(
        lambda s: s.muscles.rise, unit="s", positive=True,
        help="duration of the muscles' one activation ramp, onset to full pull (a scene without an activation curve)")
    lambda_max: ArrayLike | None = parameter(
        lambda s: s.lambda_max, unit="", positive=True, help="breaking stretch λ_max of fully glued, moist saliva")
    initial_moisture: ArrayLike | None = parameter(
        lambda s: s.moisture.initial, unit="moisture", positive=True, help="saliva moisture M0 at t = 0")
    tau: ArrayLike | None = parameter(
        lambda s: s.tau, unit="", positive=True, help="damage temperature τ of the smooth breaking (stretch units)")
    activation: ArrayLike | None = parameter(
        lambda s: s.muscles.curve.values, unit="", positive=False,
        help="the muscle activation curve's knot values (K,): a fit's are those of a rectified spline, "
             "a(t) = w softplus(spline/w) > 0 (a scene with an activation curve; jaxlips.lips.activation)")
    glue_profile: ArrayLike | None = parameter(
        lambda s: s.glue_profile.coefficients, unit="log glue", positive=False,
        help="the glue profile's coefficients (N,) along the mouth line, in log space: g(x) = glue_strength "
             "exp(B(x) c) / mean (a scene with a glue profile; jaxlips.lips.glue_profile)")

    def names(self) -> tuple[str, ...]:
        """The fields that are set, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(self) if getattr(self, f.name) is not None)

    def values(self) -> dict[str, float]:
        """The set fields as Python floats; an array field (the activation's knots) as one entry per
        element, ``name[k]`` (:func:`flat_names`)."""
        out = {}
        for n in self.names():
            v = jnp.asarray(getattr(self, n))
            if v.ndim == 0:
                out[n] = float(v)
            else:
                out.update({f"{n}[{k}]": float(x) for k, x in enumerate(v.reshape(-1))})
        return out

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


#: what a scene needs to hold an array parameter (for the error when it has none)
_NEEDS = {"activation": "an activation needs a scene with an activation curve",
          "glue_profile": "a glue profile needs a scene with one: Scene.with_glue_profile"}


def apply_parameters(scene, params: LipParameters):
    """``scene`` with every set field of ``params`` in its place (traceable: jvp/vmap flow through)."""
    out = scene
    for name in params.names():
        where = PARAMETER_INFO[name].where
        old = _where_or_none(out, name)
        if old is None:
            raise ValueError(f"the scene has no {name} to set ({_NEEDS.get(name, 'not in this scene')})")
        new = jnp.broadcast_to(jnp.asarray(getattr(params, name), old.dtype), jnp.shape(old))
        out = eqx.tree_at(where, out, new)
    return out


def _where_or_none(scene, name):
    try:
        return PARAMETER_INFO[name].where(scene)
    except AttributeError:  # e.g. the activation's knots of a scene driven by the one ramp
        return None


def scene_parameters(scene, names: Iterable[str] | None = None) -> LipParameters:
    """The scene's current values of ``names`` (default: all the scene has) as a :class:`LipParameters`."""
    if names is None:
        return LipParameters(**{n: _where_or_none(scene, n) for n in PARAMETER_INFO})
    names = tuple(names)
    unknown = [n for n in names if n not in PARAMETER_INFO]
    if unknown:
        raise ValueError(f"unknown parameter(s) {', '.join(unknown)}: use {', '.join(PARAMETER_INFO)}")
    missing = [n for n in names if _where_or_none(scene, n) is None]
    if missing:
        raise ValueError(f"the scene has no {', '.join(missing)} ({'; '.join(_NEEDS.get(n, n + ' is not in this scene') for n in missing)})")
    return LipParameters(**{n: PARAMETER_INFO[n].where(scene) for n in names})


def flat_names(params: LipParameters) -> tuple[str, ...]:
    """The set fields' names, one per element, in the order of their flattening (``ravel_pytree``):
    a scalar by its name, an array field as ``name[0]``, ``name[1]``, ..."""
    out = []
    for n in params.names():
        v = jnp.asarray(getattr(params, n))
        out += [n] if v.ndim == 0 else [f"{n}[{k}]" for k in range(v.size)]
    return tuple(out)


def base_name(flat: str) -> str:
    """``"activation[3]"`` -> ``"activation"``; a scalar's name as it is."""
    return flat.split("[", 1)[0]


def is_positive(flat: str) -> bool:
    """Whether the parameter of a flat name (``"activation[3]"`` too) is positive, so fitted as its logarithm."""
    return PARAMETER_INFO[base_name(flat)].positive
