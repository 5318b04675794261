"""Selective mass scaling of the slit row: a time step set by the tissue, not by the saliva layer.

The lips are joined by one row of elements, the *slit row*: the 0.3 mm saliva layer inside the mouth
and, beyond the corners, tissue of the same thickness. Each slit-row element joins node *pairs*, a
lower node (y = −t/2) and the upper node above it (y = +t/2). The thickness mode of these thin
elements, the pair's two nodes vibrating against each other, is the fastest mode of the mouth: the
saliva (K = 191 kPa) allows only ~2e-5 s by the element estimate L/c (3.9e-5 s on the paper mesh by a
power iteration of the whole model, :func:`stable_time_step`), the thin tissue ~1.1e-4 s (1.8e-4 s
global), while the rest of the tissue allows ≥ 2e-4 s. No metric sees that vibration: an intact layer
only holds the lips together quasi-statically, and then breaks.

The formulation (chosen of three, see below): add inertia β_p to the *relative* motion of each pair
only. The mass matrix of pair p, per displacement component, is the 2×2 block

    M_p = [[m_l + β_p,  −β_p     ],
           [−β_p,       m_u + β_p]]

so a pair moving together (any translation, the lips' opening included) has exactly its lumped mass
m_l + m_u, and the muscles' mass-weighted pull is unchanged, while the pair's stretch mode of
stiffness k_p gets ω² = k_p / (m_l m_u/(m_l + m_u) + β_p) ≤ k_p/β_p. The damping stays α·m (lumped):
the added inertia is numerical, not physical. The explicit central-difference step stays explicit and
cheap: the lumped update of every node, then a closed-form 2×2 correction per pair
(:func:`correct_update`).

β_p = Σ_e b_e (1 − d_e) over the slit-row elements e at the pair, with
``b_e = SAFETY · (k_e/4) · Δt²/4`` and k_e = (K_e + 4μ_e/3) V_e / t_e² the element's stiffness across
the row (shared by its 4 pairs), so every pair's stretch mode stays at ``ω Δt ≤ 2/√SAFETY`` whatever
the damage: the saliva's inertia fades with its stiffness as it breaks (d_e → 1), and a broken layer
leaves the lips with their physical inertia alone. ``b_e ∝ Δt²``: at the reference step the added
inertia is negligible, and it vanishes as Δt → 0. The thin tissue beyond the corners gets the same
treatment with d_e = 0 (its relative motion across 0.3 mm is the commissure's small stretch).

Why this and not the other two (measured on this 2-core CPU, see ``benchmarks/bench_timestep.py``):

* (a) selective mass scaling of the layer's stretch mode — this module. The pairs' stretch modes no
  longer limit the step (power iteration, intact layer: coarse 7.7e-5 → 2.8e-4 s, medium 5.0e-5 →
  1.8e-4 s, paper 3.9e-5 → 1.4e-4 s); what limits it then is the saliva's hourglass control of its
  in-plane mode, which is part of the reference's physics and kept (see :mod:`jaxlips.lips.scene`). The
  per-step cost grows by a gather and a scatter of the pairs; 1 s of ``single`` at paper resolution
  runs 9–10× faster than the reference (``benchmarks/bench_timestep.py``). The intact layer's
  stretch mode keeps a period of ~π·√SAFETY·Δt ≈ 1.3 ms, 13 times shorter than a 60 fps frame. That
  the added inertia does not change the metrics needs two things shared by both formulations
  (:mod:`jaxlips.lips.saliva`, :mod:`jaxlips.lips.simulate`): the layer breaks on its stretch filtered
  over 3 ms, not on the peaks of its thickness vibration, which the added inertia slows (with the raw
  stretch the coarse ``single``'s smooth width differed from the reference's by 0.14 W and paper-mesh
  columns broke up to 13 frames apart); and the damage acts in the step it is reached (a step's lag
  delayed the scaled opening by 0.02 W in height). With both, on the coarse mesh every column breaks
  in the reference's frame or one apart with no pair in the opposite order, and the smooth curves
  agree within 0.004 W and 0.0014 W² (tests/lips/test_timestep.py).
* (b) subcycling the layer's nodes at a smaller step inside each tissue step: those nodes are the lip
  surfaces themselves (the whole inner face of both lips), so each tissue step would evaluate the
  saliva and its adjacent tissue row ~10 times, with the tissue force held across substeps; it keeps
  the layer's vibration that nobody needs, costs more per step, and its interface between step sizes
  needs its own stability analysis.
* (c) a zero-thickness cohesive interface: the traction–separation law with the layer's stiffness is
  a spring k_p between the same two nodes, with the same lumped masses, so it sets the same step;
  it only helps with a softer law (other physics) or with the inertia of (a) anyway.

Pairs are found from the mesh (:meth:`~jaxlips.lips.mesh.LipMesh.slit_pairs`); the mass matrix is applied
and inverted by :func:`apply_mass` / :func:`solve_mass` (power iteration, tests).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

__all__ = ["SAFETY", "SlitInertia", "make_slit_inertia", "correct_update", "apply_mass", "solve_mass"]

#: b_e = SAFETY · (k_e/4) · Δt²/4: each pair's stretch mode at ω Δt ≤ 2/√SAFETY = 1 (stability needs ≤ 2).
SAFETY = 4.0


class SlitInertia(eqx.Module):
    """The slit row's added relative inertia (P pairs, Z slit-row elements, S saliva elements).

    Attributes:
        lower, upper: (P,) node ids of each pair (upper above lower).
        pair_of: (Z, 4) the pair ids of each slit-row element's four across-row edges.
        beta_element: (Z,) b_e (kg): each element's share of added inertia at each of its 4 pairs.
        saliva_index: (Z,) index of the element in the scene's saliva damage (S,), or −1 for tissue.
    """

    lower: Int[Array, " P"]
    upper: Int[Array, " P"]
    pair_of: Int[Array, "Z 4"]
    beta_element: Float[Array, " Z"]
    saliva_index: Int[Array, " Z"]

    @property
    def num_pairs(self) -> int:
        return int(self.lower.shape[0])

    def beta(self, damage: Float[Array, " S"] | None) -> Float[Array, " P"]:
        """β_p (kg) per pair at saliva damage ``damage`` (S,) (None: intact)."""
        b = self.beta_element
        if damage is not None:
            is_sal = self.saliva_index >= 0
            d = jnp.where(is_sal, damage[jnp.maximum(self.saliva_index, 0)], 0.0)
            b = b * (1.0 - d)
        contrib = jnp.broadcast_to(b[:, None], self.pair_of.shape).reshape(-1)
        return jnp.zeros(self.lower.shape[0], b.dtype).at[self.pair_of.reshape(-1)].add(contrib)


def make_slit_inertia(pairs: np.ndarray, pair_of: np.ndarray, stiffness: np.ndarray, saliva_index: np.ndarray,
                      dt: float, dtype=jnp.float32, safety: float | None = None) -> SlitInertia:
    """Build :class:`SlitInertia` from the mesh's pairs (P, 2) (lower, upper), each slit-row element's
    pair ids (Z, 4), its across-row stiffness k_e = (K + 4μ/3) V / t² (Z,) (N/m), its saliva index
    (Z,) (−1 for tissue) and the time step ``dt`` (s)."""
    pairs = np.asarray(pairs, np.int64)
    k = np.asarray(stiffness, np.float64)
    if not np.all(np.isfinite(k)) or np.any(k < 0):
        raise ValueError("slit-row stiffness must be finite and non-negative")
    b = (SAFETY if safety is None else safety) * (k / 4.0) * dt**2 / 4.0
    return SlitInertia(
        lower=jnp.asarray(pairs[:, 0], jnp.int32),
        upper=jnp.asarray(pairs[:, 1], jnp.int32),
        pair_of=jnp.asarray(pair_of, jnp.int32),
        beta_element=jnp.asarray(b, dtype),
        saliva_index=jnp.asarray(saliva_index, jnp.int32),
    )


def correct_update(inertia: SlitInertia, beta: Float[Array, " P"], u_lumped: Float[Array, "3 N"],
                   u: Float[Array, "3 N"], u_prev: Float[Array, "3 N"], a: Float[Array, " N"], dt: float):
    """The central-difference update with the pair blocks, from the lumped one.

    With M = D + B (B = β L per pair, L the pair's Laplacian [[1, −1], [−1, 1]]) and damping C = α D,
    ``(D/Δt² + C/2Δt + B/Δt²) u⁺ = R − F + (2u − u⁻)(D + B)/Δt² + ...``. Writing u⁺ = u⁺_lumped + z,
    where u⁺_lumped = a (R − F) + b u + c u⁻ is the update without B and a = 1/(m/Δt² + α m/2Δt),
    leaves ``(1/a + B/Δt²) z = (B/Δt²)(y − u⁺_lumped)`` with y = 2u − u⁻; per pair, with
    s = β/Δt², δ = (y − u⁺_lumped)_upper − (y − u⁺_lumped)_lower and h = a_l + a_u:
    ``z_u = s a_u δ/(1 + s h)``, ``z_l = −s a_l δ/(1 + s h)``. All arrays component-first (3, N).
    """
    lo, up = inertia.lower, inertia.upper
    y = 2.0 * u - u_prev
    r = y - u_lumped
    delta = r[:, up] - r[:, lo]  # (3, P)
    s = beta / dt**2
    a_l, a_u = a[lo], a[up]
    q = s / (1.0 + s * (a_l + a_u))  # (P,)
    z_u = (q * a_u) * delta
    z_l = -(q * a_l) * delta
    return u_lumped.at[:, up].add(z_u).at[:, lo].add(z_l)


def apply_mass(inertia: SlitInertia | None, beta, mass: Float[Array, " N"], v: Float[Array, "3 N"]):
    """M v for the scaled mass matrix (lumped ``mass`` plus the pair blocks), component-first."""
    out = mass * v
    if inertia is None:
        return out
    dv = v[:, inertia.upper] - v[:, inertia.lower]
    return out.at[:, inertia.upper].add(beta * dv).at[:, inertia.lower].add(-beta * dv)


def solve_mass(inertia: SlitInertia | None, beta, mass: Float[Array, " N"], v: Float[Array, "3 N"]):
    """M⁻¹ v for the scaled mass matrix (closed form per pair), component-first."""
    x = v / mass
    if inertia is None:
        return x
    lo, up = inertia.lower, inertia.upper
    m_l, m_u = mass[lo], mass[up]
    det = m_l * m_u + beta * (m_l + m_u)
    v_l, v_u = v[:, lo], v[:, up]
    x_l = ((m_u + beta) * v_l + beta * v_u) / det
    x_u = (beta * v_l + (m_l + beta) * v_u) / det
    return x.at[:, lo].set(x_l).at[:, up].set(x_u)
