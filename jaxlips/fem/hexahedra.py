"""Reference geometry of 8-node hexahedra for one-point TLED (precomputed once, in NumPy float64).

Node order a = 0..7 with natural coordinates ξ_a ∈ {±1}³ in the VTK_HEXAHEDRON / gmsh order
(−,−,−), (+,−,−), (+,+,−), (−,+,−), (−,−,+), (+,−,+), (+,+,+), (−,+,+).

Everything here follows ``shared/docs/TLED.md`` (NiftySim's CPU path): the shape-function gradient at
the element centre D = G J⁻ᵀ, the exact trilinear volume V (2×2×2 Gauss integration of det J), and
the hourglass base vectors γ = Γ − D (Xᵀ Γ) with the geometric part of the hourglass stiffness
κ V a / 8, a = Σ D². Arrays are laid out element-last, ``(…, E)``, so that the per-element kernels in
:mod:`jaxlips.fem.kernels` vectorise over elements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaxlips.errors import MeshError

__all__ = ["XI", "HexGeometry", "hex_geometry", "element_jacobian_dets", "smallest_edge"]

#: Natural coordinates of the 8 nodes, shape (8, 3).
XI = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=np.float64,
)
#: Hourglass base vectors at the nodes, shape (8, 4): columns ξη, ηζ, ξζ, ξηζ.
GAMMA = np.stack(
    [XI[:, 0] * XI[:, 1], XI[:, 1] * XI[:, 2], XI[:, 0] * XI[:, 2], XI[:, 0] * XI[:, 1] * XI[:, 2]], axis=1
)
#: The 12 edges of a hexahedron as node-index pairs.
EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]])


@dataclass(frozen=True)
class HexGeometry:
    """Precomputed reference quantities of E hexahedra (float64, NumPy).

    Attributes:
        grad: (8, 3, E) centre gradients D_ak = ∂N_a/∂X_k.
        det_j: (E,) det J at the centre (natural → reference), positive for a valid element.
        volume: (E,) exact volume of each trilinear hexahedron.
        gamma: (8, 4, E) hourglass shape vectors γ = Γ − D (Xᵀ Γ).
        hg_geom: (E,) geometric hourglass factor V a / 8 (multiply by κ (K + 4μ/3)).
    """

    grad: np.ndarray
    det_j: np.ndarray
    volume: np.ndarray
    gamma: np.ndarray
    hg_geom: np.ndarray


def _jacobians(x_e: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """J(ξ) = Σ_a ∂N_a/∂ξ ⊗ X_a for each element; x_e (E, 8, 3), xi (3,) -> (E, 3, 3) with J[e, r, k]."""
    dn = np.empty((8, 3))
    f = (1 + XI * xi) / 2  # (8, 3) one-dimensional factors
    for r in range(3):
        others = [c for c in range(3) if c != r]
        dn[:, r] = XI[:, r] / 2 * f[:, others[0]] * f[:, others[1]]
    # N_a = Π (1 + ξ_a ξ)/2 → ∂N_a/∂ξ_r = ξ_ar/2 · Π_{c≠r} (1 + ξ_ac ξ_c)/2
    return np.einsum("ar,eak->erk", dn, x_e)


def element_jacobian_dets(x_e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """det J at the centre (E,) and at the 8 Gauss points (E, 8) of each element; x_e (E, 8, 3)."""
    centre = np.linalg.det(_jacobians(x_e, np.zeros(3)))
    g = 1 / np.sqrt(3.0)
    gauss = np.stack([np.linalg.det(_jacobians(x_e, g * XI[q])) for q in range(8)], axis=1)
    return centre, gauss


def smallest_edge(nodes: np.ndarray, conn: np.ndarray) -> np.ndarray:
    """Shortest edge length of each element, (E,)."""
    x_e = nodes[conn]
    d = x_e[:, EDGES[:, 0]] - x_e[:, EDGES[:, 1]]
    return np.sqrt((d**2).sum(-1)).min(axis=1)


def hex_geometry(nodes: np.ndarray, conn: np.ndarray) -> HexGeometry:
    """Reference geometry of every element; refuses inverted or degenerate elements.

    Args:
        nodes: (N, 3) reference coordinates (m).
        conn: (E, 8) node indices in VTK_HEXAHEDRON order.

    Raises:
        MeshError: an index is out of range, or an element has det J ≤ 0 (inverted or degenerate);
            the message names the first such element and its det J.
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    conn = np.asarray(conn)
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise MeshError(f"nodes must have shape (N, 3), got {nodes.shape}")
    if conn.ndim != 2 or conn.shape[1] != 8:
        raise MeshError(f"hexahedra must have 8 nodes each: connectivity has shape {conn.shape}")
    if conn.size and (conn.min() < 0 or conn.max() >= len(nodes)):
        bad = int(np.argmax((conn < 0).any(1) | (conn >= len(nodes)).any(1)))
        raise MeshError(f"element {bad} refers to node(s) {conn[bad].tolist()} but there are {len(nodes)} nodes")
    x_e = nodes[conn]  # (E, 8, 3)
    det_c, det_g = element_jacobian_dets(x_e)
    bad = np.flatnonzero((det_c <= 0) | (det_g <= 0).any(1))
    if bad.size:
        e = int(bad[0])
        where = "centre" if det_c[e] <= 0 else "a Gauss point"
        val = det_c[e] if det_c[e] <= 0 else det_g[e].min()
        raise MeshError(
            f"element {e} is inverted or degenerate (det J = {val:.3g} at {where}; "
            f"{bad.size} such element(s)): its nodes {conn[e].tolist()} must follow the VTK_HEXAHEDRON order"
        )
    g_nat = XI / 8.0  # (8, 3) ∂N_a/∂ξ at the centre
    jac = np.einsum("ar,eak->erk", g_nat, x_e)  # (E, 3, 3)
    det_j = np.linalg.det(jac)
    grad = np.einsum("ar,ekr->eak", g_nat, np.linalg.inv(jac))  # D = G J⁻ᵀ: (E, 8, 3)
    volume = det_g.sum(axis=1)  # 2×2×2 Gauss, unit weights
    gamma = GAMMA[None] - np.einsum("eak,ebk,bm->eam", grad, x_e, GAMMA)  # (E, 8, 4)
    a = (grad**2).sum(axis=(1, 2))
    return HexGeometry(
        grad=np.ascontiguousarray(np.moveaxis(grad, 0, -1)),
        det_j=det_j,
        volume=volume,
        gamma=np.ascontiguousarray(np.moveaxis(gamma, 0, -1)),
        hg_geom=volume * a / 8.0,
    )
