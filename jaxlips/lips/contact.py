"""Lips that close: lip–lip contact along the mouth line, and saliva that sticks again (SI units).

The lips are joined by one row of elements, the slit row (:meth:`~jaxlips.lips.mesh.LipMesh.slit_pairs`):
each of its node *pairs* p is a lower node and the upper node 0.3 mm above it. Its opening
Δ_p = u_y(upper) − u_y(lower) is 0 at rest (the lips touch through the saliva film), > 0 open.

**Contact.** Where the saliva is broken, nothing else stops closing lips from passing through each
other, so a penalty pushes each pair apart when Δ_p < 0 (y only: the mouth line's normal):

    f_p = w_p · k_p · h(−Δ_p),   h(x) = 0 (x ≤ 0),  x²/(2δ) (0 < x < δ),  x − δ/2 (x ≥ δ)

(+f_p on the upper node, −f_p on the lower one; h is C¹, so the force and its derivatives are
continuous). w_p ∈ [0, 1] is the mean damage of the slit-row elements at the pair (0 where the
saliva is intact or the row is tissue: those resist compression themselves, and the presets, which
never close, are unchanged). k_p = CONTACT_FRACTION · m_red,p/Δt² with m_red the pair's reduced
lumped mass, so the contact mode stays at ωΔt ≤ √CONTACT_FRACTION = 0.5 at any step (an explicit
code's penalty; the penetration under an acceleration a is ≈ aΔt²/CONTACT_FRACTION: 80 m/s² at the
coarse step 2.03e-4 s gives 13 µm, 4 % of the film). δ = SMOOTHING · film thickness.

**Re-forming** (ours: Leach & Maddock model only breaking; Barrielle & Stoiber's sticky springs
re-attach at random; this is deterministic and differentiable). What heals is the damage d_e of a
saliva element; it relaxes to 0 while its lips touch, at a rate set by the moisture:

    ḋ_e = −c(λ_e) · s(M(t)) · d_e / T_heal,   c(λ) = σ((λ_touch − λ)/w)

with λ_e the element's stretch across the layer (1 at rest), λ_touch = 1 + TOUCH (the film back at its
rest thickness; closing lips press it a little thinner, λ < 1), s the stickiness at the moisture of the moment
(:func:`~jaxlips.lips.moisture.stickiness`: dry lips do not re-stick), T_heal = HEAL_TIME (a film that
touches for one 60 fps frame heals most of the way). Integrated exactly over a step,
``d ← d · exp(−Δt c s / T_heal)``; the breaking then applies as before, ``d ← max(d, D(λ))``
(:func:`~jaxlips.lips.saliva.damage_update`). A re-formed bond has the threshold of its time,
λ_c(t) = 1 + (λ_max − 1) g s(M(t)): the moisture is on the clip's clock, so a bond that re-forms
after the mouth dried for a second breaks more easily. The hard switch uses c = [λ < λ_touch].
``heal_time = inf`` turns re-forming off.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

__all__ = [
    "LipContact", "make_contact", "pair_opening", "contact_stiffness", "contact_force", "heal",
    "CONTACT_FRACTION", "SMOOTHING", "TOUCH", "TOUCH_WIDTH", "HEAL_TIME",
]

#: k_p = CONTACT_FRACTION · m_red/Δt²: the contact mode at ωΔt = 0.5.
CONTACT_FRACTION = 0.25
#: δ of the C¹ penalty, as a fraction of the film thickness.
SMOOTHING = 0.01
#: the lips touch (their film can re-form) when the film is back at its thickness, λ < 1 + TOUCH: below
#: every breaking threshold λ_c = 1 + (λ_max − 1) g s of a glue that holds at all (0.064 at the paper's
#: g = 0.08). A larger TOUCH re-forms bonds that are already stretched past their threshold: with 0.1
#: (30 µm) they broke again at once, and two identical cycles no longer broke alike.
TOUCH = 0.005
#: width w of the touching sigmoid, in stretch units (c = 0.78 at the film's rest thickness, 0.5 at 1.5 µm
#: of stretch, 0.06 at λ = 1.016, the threshold of a glue of 0.02, 4e-7 at the paper's 1.064).
TOUCH_WIDTH = 0.004
#: T_heal (s): the time constant of re-forming at full stickiness (wet saliva wets the lips within a frame).
HEAL_TIME = 0.01


class LipContact(eqx.Module):
    """Contact and re-forming on the slit pairs (P pairs, S saliva elements).

    Attributes:
        lower, upper: (P,) node ids of each pair. saliva_pairs: (S, 4) the pairs of each saliva element.
        share: (P,) 1 / the number of slit-row elements at each pair (the damage weight's mean).
        smoothing: δ (m). fraction: CONTACT_FRACTION (0: no contact). heal_time: T_heal (s; inf: no re-forming). touch: λ_touch − 1. touch_width: w.
    """

    lower: Int[Array, " P"]
    upper: Int[Array, " P"]
    saliva_pairs: Int[Array, "S 4"]
    share: Float[Array, " P"]
    smoothing: Array
    fraction: Array
    heal_time: Array
    touch: Array
    touch_width: Array

    def weight(self, damage: Float[Array, " S"]) -> Float[Array, " P"]:
        """w_p: the mean damage of the slit-row elements at each pair (tissue counts as intact)."""
        d4 = jnp.broadcast_to(damage[:, None], self.saliva_pairs.shape).reshape(-1)
        return jnp.zeros(self.lower.shape[0], damage.dtype).at[self.saliva_pairs.reshape(-1)].add(d4) * self.share


def make_contact(mesh, heal_time: float = HEAL_TIME, dtype=jnp.float32) -> LipContact:
    """:class:`LipContact` for a :class:`~jaxlips.lips.mesh.LipMesh` (its slit pairs and saliva)."""
    if not heal_time > 0:
        raise ValueError(f"heal_time must be > 0 s (inf: no re-forming), got {heal_time}")
    pairs, slit, pair_of = mesh.slit_pairs()
    row = {int(el): i for i, el in enumerate(slit)}
    try:
        saliva_pairs = pair_of[[row[int(el)] for el in mesh.saliva_elements]]
    except KeyError:
        raise ValueError("every saliva element must lie in the mesh's slit row") from None
    count = np.bincount(pair_of.reshape(-1), minlength=len(pairs))
    f = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    return LipContact(
        lower=jnp.asarray(pairs[:, 0], jnp.int32),
        upper=jnp.asarray(pairs[:, 1], jnp.int32),
        saliva_pairs=jnp.asarray(saliva_pairs, jnp.int32),
        share=f(1.0 / np.maximum(count, 1)),
        smoothing=f(SMOOTHING * mesh.saliva_thickness),
        fraction=f(CONTACT_FRACTION),
        heal_time=f(heal_time),
        touch=f(TOUCH),
        touch_width=f(TOUCH_WIDTH),
    )


def pair_opening(contact: LipContact, u: Float[Array, "3 N"]) -> Float[Array, " P"]:
    """Δ_p = u_y(upper) − u_y(lower) (m): 0 at rest, < 0 where the lips pass into each other."""
    return u[1, contact.upper] - u[1, contact.lower]


def contact_stiffness(mass: Float[Array, " N"], contact: LipContact, dt: float) -> Float[Array, " P"]:
    """k_p = ``contact.fraction`` · m_red,p / Δt² (N/m) from the lumped masses (N,)."""
    m_l, m_u = mass[contact.lower], mass[contact.upper]
    return contact.fraction * (m_l * m_u / (m_l + m_u)) / dt**2


def _penalty(x: Array, delta: Array) -> Array:
    """h(x): 0 for x ≤ 0, x²/(2δ) below δ, x − δ/2 above (C¹)."""
    xp = jnp.maximum(x, 0.0)
    return jnp.where(xp < delta, xp * xp / (2.0 * delta), xp - 0.5 * delta)


def contact_force(contact: LipContact, u: Float[Array, "3 N"], damage: Float[Array, " S"],
                  stiffness: Float[Array, " P"]) -> Float[Array, "3 N"]:
    """The contact force (3, N) (N) at displacement ``u`` with saliva damage ``damage`` (module doc)."""
    f = contact.weight(damage) * stiffness * _penalty(-pair_opening(contact, u), contact.smoothing)
    fy = jnp.zeros(u.shape[1], u.dtype).at[contact.upper].add(f).at[contact.lower].add(-f)
    return jnp.zeros_like(u).at[1].set(fy)


def heal(contact: LipContact, damage: Float[Array, " S"], stretch: Float[Array, " S"], stick: Array,
         dt: float, *, hard: bool = False) -> Float[Array, " S"]:
    """One step of re-forming: ``d · exp(−Δt c(λ) s / T_heal)`` (module doc)."""
    lam_touch = 1.0 + contact.touch
    if hard:
        touching = (stretch < lam_touch).astype(damage.dtype)
    else:
        touching = jax.nn.sigmoid((lam_touch - stretch) / contact.touch_width)
    return damage * jnp.exp(-dt * touching * stick / contact.heal_time)
