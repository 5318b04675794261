"""The mouth outline the soft metrics read: the inner lip contours and the saliva strand across each
contour segment, as index arrays (:class:`MouthOutline`), and the per-segment gaps of a state."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from jaxlips.lips.mesh import LipMesh

__all__ = ["MouthOutline", "segments"]


class MouthOutline(eqx.Module):
    """The static part of the mouth needed by the soft metrics (index arrays and constants).

    Attributes (C contour entries, S saliva elements):
        upper, lower: (C,) node ids of the inner lip front edges, left → right.
        strand_weight: (C−1, S) selects the front-most saliva element of each segment (the one the
            camera sees; rows of zeros where a segment has no saliva): intact = 1 − strand_weight @ damage.
        has_strand: (C−1,) whether a segment carries saliva.
        rest_gap: the gap between the contours at rest (m). mouth_width: natural width W (m).
    """

    upper: Array
    lower: Array
    strand_weight: Array
    has_strand: Array
    rest_gap: float = eqx.field(static=True)
    mouth_width: float = eqx.field(static=True)

    @staticmethod
    def of(mesh: LipMesh) -> "MouthOutline":
        n_seg = len(mesh.upper_contour) - 1
        n_sal = len(mesh.saliva_elements)
        weight = np.zeros((n_seg, n_sal))
        # the camera sees the front-most saliva element of each column (the others' front faces are
        # interior faces, not drawn): that one decides whether the strand is intact
        depth = mesh.nodes[mesh.elements[mesh.saliva_elements]][:, :, 2].mean(axis=1)
        for c in np.unique(mesh.saliva_column):
            members = np.flatnonzero(mesh.saliva_column == c)
            weight[c, members[np.argmax(depth[members])]] = 1.0
        counts = weight.sum(axis=1, keepdims=True)
        return MouthOutline(
            upper=jnp.asarray(mesh.upper_contour),
            lower=jnp.asarray(mesh.lower_contour),
            strand_weight=jnp.asarray(weight),
            has_strand=jnp.asarray(counts[:, 0] > 0),
            rest_gap=float(np.median(mesh.rest_gap)),
            mouth_width=float(mesh.mouth_width),
        )


def segments(outline: MouthOutline, positions: Array, damage: Array | None, subdivide: int = 1):
    """Per contour segment (C−1,) or sub-segment ((C−1)·subdivide,): gap, length Δx, intact strand.

    Sub-segments sample the straight lines between contour nodes at their midpoints, so an opening's
    end inside a segment is resolved to a fraction 1/subdivide of the segment.
    """
    up = positions[outline.upper, :2]
    lo = positions[outline.lower, :2]
    gap_nodes = up[:, 1] - lo[:, 1]
    dx = 0.5 * ((up[1:, 0] - up[:-1, 0]) + (lo[1:, 0] - lo[:-1, 0]))
    if damage is None:
        intact = outline.has_strand.astype(positions.dtype)
    else:
        intact = jnp.where(outline.has_strand, 1.0 - outline.strand_weight @ damage, 0.0)
    s = (jnp.arange(subdivide, dtype=positions.dtype) + 0.5) / subdivide  # (K,)
    gap = gap_nodes[:-1, None] * (1.0 - s) + gap_nodes[1:, None] * s  # (C−1, K)
    dx = jnp.broadcast_to(dx[:, None] / subdivide, gap.shape)
    intact = jnp.broadcast_to(intact[:, None], gap.shape)
    return gap.reshape(-1), dx.reshape(-1), intact.reshape(-1)
