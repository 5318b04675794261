"""The TLED element kernels: internal forces, deformation gradients, strain energy, lumped masses.

One-point integration at the element centre with Flanagan–Belytschko-style hourglass control acting
on the total displacement and neo-Hookean stress (:mod:`jaxlips.fem.materials`). Displacements are
component-first, ``(3, N)``, inside the kernels; the model-level functions take ``(N, 3)``.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxlips.fem.materials import det3, neo_hookean_pk1
from jaxlips.fem.model import TLEDModel

__all__ = [
    "ElementKernel", "kernel_force", "kernel_force_with", "internal_force", "deformation_gradient", "strain_energy",
    "lumped_mass",
]


class ElementKernel(eqx.Module):
    """The model's per-element arrays, arranged for the step.

    Built once per jitted call, outside the time loop. The corner node ids are 8 separate (E,)
    vectors, so that the gather reads independent contiguous buffers: measured 1.8× faster on this
    CPU than slicing the stacked (8, E) array in the step.
    """

    conn: tuple  # 8 × (E,) node ids
    conn_flat: Array  # (8E,) node id of corner a·E + e
    grad: Array  # (8, 3, E) ∂N_a/∂X_j at the centre
    gamma: Array  # (8, 4, E) hourglass base vectors
    p_scale: Array  # (E,) volume
    k_hg: Array  # (E,) hourglass stiffness κ V a/8 (K + 4μ/3)
    mu: Array
    bulk: Array
    incidence: Array  # (N, M)
    assembly: str = eqx.field(static=True)
    num_nodes: int = eqx.field(static=True)

    @staticmethod
    def of(model: "TLEDModel") -> "ElementKernel":
        return ElementKernel(
            conn=tuple(model.conn[a] for a in range(8)),
            conn_flat=model.conn.reshape(-1),
            grad=model.grad,
            gamma=model.gamma,
            p_scale=model.volume,
            k_hg=model.hg_kappa * model.hg_geom * (model.bulk + (4.0 / 3.0) * model.mu),
            mu=model.mu,
            bulk=model.bulk,
            incidence=model.incidence,
            assembly=model.assembly,
            num_nodes=model.num_nodes,
        )


# How the kernels are written, measured on this CPU (coarse and paper mouths, float32 and float64):
# * the corners are gathered as 24 separate (E,) vectors and stacked to (3, 8, E); the element
#   forces are assembled from 8 separate (E,) vectors per component (sliced off the stacked result,
#   concatenated, scattered). Scattering the (3, 8E) reshape of the stacked forces instead made a
#   force evaluation 3× slower (99 against 33 µs on the coarse mouth).
# * in between, the sums over the corners, the three gradient directions and the four hourglass
#   modes are broadcast-multiply-reduce expressions on the stacked arrays. Written out as sums of
#   (E,) vectors (the previous form) the step was ~1200 operations and its forward-mode Jacobian
#   program took 12–15 s to compile on the coarse mouth; as reductions 6–7 s, and the step runs as
#   fast or faster (the residuals 0.39–0.46 → 0.21–0.26 s, their Jacobian 1.5–2.3 → 1.05–1.12 s;
#   paper mouth 2.29 → 1.74 s and 10.5 → 9.7 s; float64 Jacobian 5.1 → 1.9 s).
#   jax 0.10's YNNPACK reduce fusion miscompiles float32 multiply-then-reduce over a middle axis
#   for large E; importing jaxlips turns that fusion off (``jaxlips/__init__.py``;
#   tests/fem/test_tled.py::test_float32_matches_float64_on_large_mesh).


def _corners(k: ElementKernel, u_t: Array) -> Array:
    """(3, 8, E): component i of the displacement of corner a of every element."""
    return jnp.stack([jnp.stack([u_t[i][k.conn[a]] for a in range(8)]) for i in range(3)])


def _deformation_gradient(k: ElementKernel, u_e: Array) -> Array:
    """F (3, 3, E) = I + Σ_a u_a ⊗ ∂N_a/∂X from the corner displacements (3, 8, E)."""
    eye = jnp.eye(3, dtype=u_e.dtype)[:, :, None]
    return eye + jnp.sum(u_e[:, :, None, :] * k.grad[None], axis=1)


def _hourglass_modes(k: ElementKernel, u_e: Array) -> Array:
    """(3, 4, E): Σ_a u_a γ_a,m, the displacement's hourglass mode amplitudes."""
    return jnp.sum(u_e[:, :, None, :] * k.gamma[None], axis=1)


def _element_forces(k: ElementKernel, u_e: Array, f_def: Array, scale: Array | None) -> Array:
    """(3, 8, E): component i of the nodal force V · P ∂N_a/∂X + k γ γᵀ u on corner a, times
    ``scale``."""
    p = neo_hookean_pk1(f_def, k.mu, k.bulk) * k.p_scale
    k_hg = k.k_hg
    if scale is not None:
        p, k_hg = p * scale, k_hg * scale
    modes = _hourglass_modes(k, u_e) * k_hg
    return jnp.sum(p[:, None, :, :] * k.grad[None], axis=2) + jnp.sum(k.gamma[None] * modes[:, None], axis=2)


def _assemble_component(k: ElementKernel, values: list[Array]) -> Array:
    """8 × (E,) corner values -> (N,) nodal sums."""
    dtype = values[0].dtype
    if k.assembly == "scatter":
        return jnp.zeros(k.num_nodes, dtype).at[k.conn_flat].add(jnp.concatenate(values))
    padded = jnp.concatenate(list(values) + [jnp.zeros(1, dtype)])
    return padded[k.incidence].sum(axis=-1)


def kernel_force(k: ElementKernel, u_t: Array, element_scale: Array | None = None) -> tuple[Array, Array]:
    """Internal force (3, N) and the deformation gradients (3, 3, E) at displacement u_t (3, N);
    ``element_scale`` (E,) multiplies each element's elastic and hourglass forces."""
    force, f_def, _ = kernel_force_with(k, u_t, lambda f: (element_scale, None))
    return force, f_def


def kernel_force_with(k: ElementKernel, u_t: Array, scale_of) -> tuple[Array, Array, object]:
    """:func:`kernel_force` whose element scale depends on the deformation it is applied to:
    ``scale_of(F) -> (scale (E,), extra)`` is called with the deformation gradients (3, 3, E) at
    ``u_t`` (a damage updated from the stretch of this very step); returns (force, F, extra)."""
    u_e = _corners(k, u_t)
    f_def = _deformation_gradient(k, u_e)
    scale, extra = scale_of(f_def)
    fe = _element_forces(k, u_e, f_def, scale)
    return jnp.stack([_assemble_component(k, [fe[i, a] for a in range(8)]) for i in range(3)]), f_def, extra


def deformation_gradient(model: TLEDModel, u: Float[ArrayLike, "N 3"]) -> Float[Array, "E 3 3"]:
    """F = I + Σ_a u_a ⊗ ∂N_a/∂X at each element centre, for displacement ``u`` (N, 3)."""
    k = ElementKernel.of(model)
    u_t = jnp.asarray(u, model.dtype).T
    return jnp.moveaxis(_deformation_gradient(k, _corners(k, u_t)), -1, 0)


@eqx.filter_jit
def internal_force(
    model: TLEDModel, u: Float[ArrayLike, "N 3"], element_scale: Float[ArrayLike, "E"] | None = None
) -> Float[Array, "N 3"]:
    """Global internal nodal force (N) at displacement ``u`` (m), reactions included.

    ``element_scale`` (E,) multiplies each element's elastic and hourglass forces (e.g. 1 − damage).
    """
    u_t = jnp.asarray(u, model.dtype).T
    scale = None if element_scale is None else jnp.asarray(element_scale, model.dtype)
    return kernel_force(ElementKernel.of(model), u_t, scale)[0].T


@eqx.filter_jit
def strain_energy(model: TLEDModel, u: Float[ArrayLike, "N 3"]) -> Float[Array, ""]:
    """Stored energy (J): Σ_e V_e Ψ(F_e) plus the hourglass energy ½ uᵀ H u."""
    k = ElementKernel.of(model)
    u_t = jnp.asarray(u, model.dtype).T
    u_e = _corners(k, u_t)
    f_def = _deformation_gradient(k, u_e)
    j = det3(f_def)
    tr_c = jnp.sum(f_def * f_def, axis=(0, 1))
    psi = 0.5 * k.mu * (j ** (-2.0 / 3.0) * tr_c - 3.0) + 0.5 * k.bulk * (j - 1.0) ** 2
    hg = jnp.sum(_hourglass_modes(k, u_e) ** 2, axis=(0, 1))
    return jnp.sum(k.p_scale * psi + 0.5 * k.k_hg * hg)


@eqx.filter_jit
def lumped_mass(model: TLEDModel) -> Float[Array, "N"]:
    """Lumped nodal masses (kg): each element gives ρV/8 to each of its corners."""
    per_corner = model.density * model.volume / 8.0
    return _assemble_component(ElementKernel.of(model), [per_corner] * 8)
