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

__all__ = ["ElementKernel", "kernel_force", "internal_force", "deformation_gradient", "strain_energy", "lumped_mass"]


class ElementKernel(eqx.Module):
    """The model's per-element arrays split into separate (E,) vectors.

    Built once per jitted call, outside the time loop, so the step reads independent contiguous
    buffers: measured 1.8× faster on this CPU than slicing the stacked (8, 3, E) arrays in the step.
    """

    conn: tuple  # 8 × (E,) node ids
    conn_flat: Array  # (8E,) node id of corner a·E + e
    grad: tuple  # 8 × 3 × (E,)
    gamma: tuple  # 8 × 4 × (E,)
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
            grad=tuple(tuple(model.grad[a, j] for j in range(3)) for a in range(8)),
            gamma=tuple(tuple(model.gamma[a, m] for m in range(4)) for a in range(8)),
            p_scale=model.volume,
            k_hg=model.hg_kappa * model.hg_geom * (model.bulk + (4.0 / 3.0) * model.mu),
            mu=model.mu,
            bulk=model.bulk,
            incidence=model.incidence,
            assembly=model.assembly,
            num_nodes=model.num_nodes,
        )


# The kernels below are written as explicit sums of (E,)-vectors rather than broadcast-and-reduce
# expressions: XLA fuses them into a few vectorised loops over elements (several times faster on
# CPU), and jax 0.10's YNNPACK reduce fusion miscompiles float32 multiply-then-reduce over a middle
# axis for large E (results off by O(1); see ``jaxlips/__init__.py`` and
# tests/fem/test_tled.py::test_float32_matches_float64_on_large_mesh).


def _corners(k: ElementKernel, u_t: Array) -> list[list[Array]]:
    """u_e[i][a]: component i of the displacement of corner a of every element, (E,) each."""
    return [[u_t[i][k.conn[a]] for a in range(8)] for i in range(3)]


def _corner_sum(values: list[Array], weights: tuple, col: int) -> Array:
    """Σ_a values[a] · weights[a][col] over the 8 corners, (E,): written out, no reduction."""
    acc = values[0] * weights[0][col]
    for a in range(1, 8):
        acc = acc + values[a] * weights[a][col]
    return acc


def _deformation_gradient(k: ElementKernel, u_e) -> Array:
    rows = []
    for i in range(3):
        row = [_corner_sum(u_e[i], k.grad, j) for j in range(3)]
        row[i] = row[i] + 1.0
        rows.append(jnp.stack(row))
    return jnp.stack(rows)


def _element_forces(k: ElementKernel, u_e, f_def: Array, scale: Array | None) -> list[list[Array]]:
    """f[i][a]: component i of the nodal force V · P ∂N_a/∂X + k γ γᵀ u on corner a, (E,) each,
    times ``scale``. Kept as lists of vectors (not stacked): stacking to (8, E) and flattening made
    the whole step 2.6× slower on the coarse mouth (measured: 118 vs 45 µs per force evaluation)."""
    p = neo_hookean_pk1(f_def, k.mu, k.bulk) * k.p_scale
    k_hg = k.k_hg
    if scale is not None:
        p, k_hg = p * scale, k_hg * scale
    out = []
    for i in range(3):
        modes = [_corner_sum(u_e[i], k.gamma, m) * k_hg for m in range(4)]
        row = []
        for a in range(8):
            f = p[i, 0] * k.grad[a][0] + p[i, 1] * k.grad[a][1] + p[i, 2] * k.grad[a][2]
            for m in range(4):
                f = f + k.gamma[a][m] * modes[m]
            row.append(f)
        out.append(row)
    return out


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
    u_e = _corners(k, u_t)
    f_def = _deformation_gradient(k, u_e)
    fe = _element_forces(k, u_e, f_def, element_scale)
    return jnp.stack([_assemble_component(k, c) for c in fe]), f_def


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
    hg = 0.0
    for i in range(3):
        for m in range(4):
            mode = _corner_sum(u_e[i], k.gamma, m)
            hg = hg + mode * mode
    return jnp.sum(k.p_scale * psi + 0.5 * k.k_hg * hg)


@eqx.filter_jit
def lumped_mass(model: TLEDModel) -> Float[Array, "N"]:
    """Lumped nodal masses (kg): each element gives ρV/8 to each of its corners."""
    per_corner = model.density * model.volume / 8.0
    return _assemble_component(ElementKernel.of(model), [per_corner] * 8)
