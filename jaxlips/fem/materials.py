"""Constitutive law: compressible neo-Hookean tissue, as NiftySim's ``NH`` material.

Strain energy Ψ = μ/2 (J^(−2/3) tr C − 3) + K/2 (J − 1)², with μ the shear modulus and K the bulk
modulus (Pa), C = FᵀF and J = det F. The second Piola–Kirchhoff stress is

    S = μ J^(−2/3) (I − (tr C / 3) C⁻¹) + K J (J − 1) C⁻¹,

and the solver uses the first Piola–Kirchhoff stress P = F S, written without inverting C:
F C⁻¹ = F⁻ᵀ = cof(F) / J, so P = μ J^(−2/3) (F − (tr C / 3) cof(F) / J) + K (J − 1) cof(F).

Tensors are stored component-first, ``(3, 3, …)``, so every operation vectorises over the trailing
(element) axes.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

__all__ = ["NeoHookean", "det3", "cofactor3", "neo_hookean_pk1", "neo_hookean_pk2"]


class NeoHookean(eqx.Module):
    """Neo-Hookean material of one element set: shear modulus ``mu`` (Pa), bulk modulus ``bulk`` (Pa)
    and mass density ``density`` (kg/m³)."""

    mu: float
    bulk: float
    density: float = 1000.0

    def __check_init__(self):
        if not (self.mu > 0 and self.bulk > 0 and self.density > 0):
            raise ValueError(
                f"neo-Hookean parameters must be positive: mu={self.mu}, bulk={self.bulk}, density={self.density}"
            )

    @property
    def wave_speed(self) -> float:
        """Dilatational wave speed √((K + 4μ/3)/ρ) (m/s), which sets the critical time step."""
        return float(((self.bulk + 4.0 * self.mu / 3.0) / self.density) ** 0.5)


def det3(a: Float[Array, "3 3 *b"]) -> Float[Array, "*b"]:
    """Determinant of 3×3 matrices stored as (3, 3, …)."""
    return (
        a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
        - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
        + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0])
    )


def cofactor3(a: Float[Array, "3 3 *b"]) -> Float[Array, "3 3 *b"]:
    """Cofactor matrices cof(A) = det(A) A⁻ᵀ of 3×3 matrices stored as (3, 3, …)."""
    c = [[None] * 3 for _ in range(3)]
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            c[i][j] = a[i1, j1] * a[i2, j2] - a[i1, j2] * a[i2, j1]
    return jnp.stack([jnp.stack(row) for row in c])


def neo_hookean_pk1(
    f: Float[Array, "3 3 *b"], mu: Float[ArrayLike, "*b"], bulk: Float[ArrayLike, "*b"]
) -> Float[Array, "3 3 *b"]:
    """First Piola–Kirchhoff stress P = F S (Pa) of the neo-Hookean law, F stored as (3, 3, …)."""
    cof = cofactor3(f)
    j = det3(f)
    tr_c = jnp.sum(f * f, axis=(0, 1))
    iso = mu * j ** (-2.0 / 3.0)
    return iso * (f - (tr_c / (3.0 * j)) * cof) + (bulk * (j - 1.0)) * cof


def neo_hookean_pk2(
    f: Float[Array, "3 3 *b"], mu: Float[ArrayLike, "*b"], bulk: Float[ArrayLike, "*b"]
) -> Float[Array, "3 3 *b"]:
    """Second Piola–Kirchhoff stress S (Pa) by the textbook formula (reference for tests)."""
    c = jnp.einsum("ki...,kj...->ij...", f, f)
    j = det3(f)
    c_inv = cofactor3(c) / (j * j)  # C symmetric: cof(C)ᵀ = cof(C)
    tr_c = c[0, 0] + c[1, 1] + c[2, 2]
    eye = jnp.eye(3).reshape((3, 3) + (1,) * (f.ndim - 2))
    return mu * j ** (-2.0 / 3.0) * (eye - tr_c / 3.0 * c_inv) + bulk * j * (j - 1.0) * c_inv
