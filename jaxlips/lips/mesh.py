"""A procedural mouth: a hexahedral tissue slab with two rounded lips glued by a thin saliva layer.

The reference work (Leach & Maddock 2018/2019, ``shared/docs/PAPER.md``) used a 3,414-hexahedron
mesh of the lower front half of a face, extruded from a surface scan, which we do not have. This
module builds a structured stand-in with the same ingredients, in NumPy, SI units (metres):

* axes: x left → right along the mouth, y up, z toward the viewer (a frontal orthographic camera
  looks along −z); the posterior (deep) surface is z = 0, the front (skin) surface z ≈ depth, bulging
  forward on the lips;
* one row of elements between the lips, one element thick in y and exactly ``saliva_thickness``
  thick: SALIVA elements over the central ``saliva_fraction`` of the mouth, *no* elements between the
  saliva and each corner (the lips touch there but are not glued), ordinary TISSUE beyond the corners
  (where the upper and lower face join);
* the upper lip (nodes with y ≥ +t/2) and the lower lip (y ≤ −t/2) therefore share no node inside the
  mouth: they are joined only through the saliva elements and by the tissue beyond the corners.

Everything is built by :func:`mouth_mesh` and returned as an immutable :class:`LipMesh`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = [
    "Region",
    "Body",
    "TISSUE",
    "SALIVA",
    "SKIN",
    "UPPER_LIP",
    "LOWER_LIP",
    "Resolution",
    "RESOLUTIONS",
    "MIN_SALIVA_THICKNESS",
    "LipMesh",
    "mouth_mesh",
    "boundary_faces",
    "lip_profile",
    "mouth_profile",
]


class Region(enum.IntEnum):
    """Material region of an element (``LipMesh.region``)."""

    TISSUE = 0
    SALIVA = 1


class Body(enum.IntEnum):
    """Rendering body of an element (``LipMesh.body``). ``Body.SALIVA == Region.SALIVA``."""

    SKIN = 0
    SALIVA = 1
    UPPER_LIP = 2
    LOWER_LIP = 3


TISSUE = int(Region.TISSUE)
SALIVA = int(Region.SALIVA)  # the same value in Region and Body
SKIN = int(Body.SKIN)
UPPER_LIP = int(Body.UPPER_LIP)
LOWER_LIP = int(Body.LOWER_LIP)

#: Thinnest saliva layer accepted (m). With the paper's Δt = 1e-5 s and saliva K = 191 kPa,
#: μ = 7.7 kPa, ρ = 1050 kg/m³ the dilatational wave speed is 13.8 m/s, so an element thinner than
#: ~0.14 mm is unstable; 0.3 mm keeps a factor ~2 of margin (critical step ≈ 2.2e-5 s).
MIN_SALIVA_THICKNESS = 3e-4

#: Peak of the sagittal lip profile, as a fraction of the lip height from the slit.
_LIP_PEAK = 0.4

# Local faces of a VTK_HEXAHEDRON, each ordered counter-clockwise seen from outside the element.
_HEX_FACES = np.array(
    [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]], dtype=np.int64
)


@dataclass(frozen=True)
class Resolution:
    """Element counts of the structured grid.

    Attributes:
        mouth_columns: columns of uniform width between the two mouth corners (≥ 4).
        side_columns: columns of uniform width beyond each corner, to the slab's side edge (≥ 1).
        half_rows: rows above the slit row (and as many below), graded finer toward the mouth line (≥ 2).
        layers: element layers through the depth z (≥ 1), uniform in z along each node column.
        growth: ratio of successive row heights going away from the slit (≥ 1; 1 = uniform);
            ``None`` → 1 + 1.6 / half_rows.
    """

    mouth_columns: int
    side_columns: int
    half_rows: int
    layers: int
    growth: float | None = None

    @property
    def grid_shape(self) -> tuple[int, int, int]:
        """(nx, ny, nz) cells of the full grid, slit row and void cells included."""
        return (self.mouth_columns + 2 * self.side_columns, 2 * self.half_rows + 1, self.layers)

    @property
    def row_growth(self) -> float:
        return 1.0 + 1.6 / self.half_rows if self.growth is None else float(self.growth)


#: Named resolution levels. Element counts at the default geometry (void cells removed):
#: coarse 284, medium 1218, paper 3342 (the paper's mesh had 3414).
RESOLUTIONS: dict[str, Resolution] = {
    "coarse": Resolution(mouth_columns=14, side_columns=1, half_rows=4, layers=2),
    "medium": Resolution(mouth_columns=20, side_columns=2, half_rows=8, layers=3),
    "paper": Resolution(mouth_columns=30, side_columns=3, half_rows=15, layers=3),
}


@dataclass(frozen=True, eq=False)
class LipMesh:
    """An immutable hexahedral mouth mesh (NumPy arrays, read-only; SI units).

    E elements, N nodes, S saliva elements, C contour columns, Q front faces.

    Attributes:
        nodes: (N, 3) reference coordinates (m).
        elements: (E, 8) node ids, VTK_HEXAHEDRON order, all positively oriented.
        region: (E,) ``TISSUE`` (0) or ``SALIVA`` (1): the material of each element.
        body: (E,) ``SKIN`` (0), ``SALIVA`` (1), ``UPPER_LIP`` (2) or ``LOWER_LIP`` (3), for rendering.
            A tissue element is lip when its centre is within ``lip_height`` of the slit face (above
            for the upper lip, below for the lower) and within ``mouth_width/2 + lip_margin`` of the
            mid-line in x; everything else that is tissue (the slit row beyond the corners included)
            is skin.
        fixed_nodes: (F,) sorted node ids to clamp: the union of ``posterior_nodes`` and
            ``border_nodes``. Note that the posterior lip nodes (z = 0) are part of it.
        posterior_nodes: sorted ids of every node on the posterior surface z = 0.
        border_nodes: sorted ids of every node on the slab's four side faces x = ±width/2 and
            y = ±height/2 (all depths, the front rim included).
        saliva_elements: (S,) element ids of the saliva layer, ordered left → right (by column, then by
            layer from back to front when there are several layers).
        saliva_normal: (S, 3) unit reference normal of the layer at each saliva element, pointing from the
            lower lip to the upper lip (+y for this mesh).
        saliva_position: (S,) x of the element centre over half the mouth width, in [−1, 1], ascending.
        saliva_column: (S,) contour segment of each saliva element: it lies between contour entries
            ``c`` and ``c + 1``.
        corners: (2, 3) left and right mouth corners on the front surface: x = ∓mouth_width/2, y = 0,
            z the front surface there (midway between the two contour end nodes).
        upper_contour, lower_contour: (C,) node ids along the front edge (largest z) of the inner lip
            boundaries: the bottom face of the upper lip (y = +t/2) and the top face of the lower lip
            (y = −t/2), left corner → right corner, one entry per node column of the mouth, equal x
            at each index. The two end entries are the corners, where the lips join.
        front_faces: (Q, 4) node ids of the boundary quads whose outward normal has a +z component,
            counter-clockwise seen from +z.
        front_face_element, front_face_body: (Q,) the element each front face belongs to, its body.
        x_lines, y_lines: (nx+1,), (ny+1,) the grid's node coordinates in x and y (z varies per column).
        grid_shape: (nx, ny, nz) cells of the grid; node (i, j, k) has id ``(k (ny+1) + j)(nx+1) + i``.
        slit_row: j of the slit row (its nodes are layers j = slit_row (lower) and slit_row + 1 (upper)).
        corner_columns: (i_left, i_right) node columns of the two corners.
        width, height, depth, saliva_thickness, saliva_fraction, lip_height, lip_bulge, lip_roll,
            lip_margin: the geometry it was built with (see :func:`mouth_mesh`).
        resolution: the :class:`Resolution` used.

    Rest gap: at rest ``rest_gap = y[upper_contour] − y[lower_contour]`` equals ``saliva_thickness``
    at every contour column — inside the glued part (across the saliva) and also where the lips touch
    without glue (the void cells near the corners are as thick as the saliva row). Treat a gap of
    ``saliva_thickness`` or less as closed; an opening is gap − saliva_thickness.
    """

    TISSUE: ClassVar[int] = TISSUE
    SALIVA: ClassVar[int] = SALIVA
    SKIN: ClassVar[int] = SKIN
    UPPER_LIP: ClassVar[int] = UPPER_LIP
    LOWER_LIP: ClassVar[int] = LOWER_LIP

    nodes: np.ndarray
    elements: np.ndarray
    region: np.ndarray
    body: np.ndarray
    fixed_nodes: np.ndarray
    posterior_nodes: np.ndarray
    border_nodes: np.ndarray
    saliva_elements: np.ndarray
    saliva_normal: np.ndarray
    saliva_position: np.ndarray
    saliva_column: np.ndarray
    corners: np.ndarray
    upper_contour: np.ndarray
    lower_contour: np.ndarray
    front_faces: np.ndarray
    front_face_element: np.ndarray
    front_face_body: np.ndarray
    x_lines: np.ndarray
    y_lines: np.ndarray
    grid_shape: tuple[int, int, int]
    slit_row: int
    corner_columns: tuple[int, int]
    width: float
    height: float
    depth: float
    saliva_thickness: float
    saliva_fraction: float
    lip_height: float
    lip_bulge: float
    lip_roll: float
    lip_margin: float
    resolution: Resolution

    def __post_init__(self):
        for name, value in vars(self).items():
            if isinstance(value, np.ndarray):
                value.setflags(write=False)

    # ---- sizes
    def fingerprint(self) -> str:
        """A digest of the geometry (nodes, elements, regions, bodies, fixed nodes and the saliva
        layer): equal meshes have equal fingerprints. Computed once."""
        cached = self.__dict__.get("_fingerprint")
        if cached is None:
            import hashlib

            h = hashlib.sha1()
            for a in (self.nodes, self.elements, self.region, self.body, self.fixed_nodes, self.saliva_elements,
                      self.upper_contour, self.lower_contour):
                h.update(np.ascontiguousarray(a).tobytes())
            cached = h.hexdigest()
            object.__setattr__(self, "_fingerprint", cached)
        return cached

    def __eq__(self, other) -> bool:
        """Equal geometry (see :meth:`fingerprint`): a scene carries its mesh as a static field, and
        two scenes built on equal meshes share compiled code."""
        return isinstance(other, LipMesh) and (other is self or other.fingerprint() == self.fingerprint())

    def __hash__(self) -> int:
        return hash(self.fingerprint())

    @property
    def num_nodes(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def num_elements(self) -> int:
        return int(self.elements.shape[0])

    @property
    def tissue_elements(self) -> np.ndarray:
        """(E − S,) ids of the tissue elements, ascending."""
        return np.flatnonzero(self.region == TISSUE)

    @property
    def mouth_width(self) -> float:
        """Natural mouth width: the corner-to-corner distance at rest (m)."""
        return float(np.linalg.norm(self.corners[1] - self.corners[0]))

    @property
    def rest_gap(self) -> np.ndarray:
        """(C,) y_upper − y_lower along the contours at rest (= ``saliva_thickness`` everywhere)."""
        return self.nodes[self.upper_contour, 1] - self.nodes[self.lower_contour, 1]

    @property
    def glued_columns(self) -> np.ndarray:
        """(C − 1,) bool per contour segment: True where a saliva column joins the lips."""
        out = np.zeros(len(self.upper_contour) - 1, bool)
        out[self.saliva_column] = True
        return out

    def node_id(self, i, j, k):
        """Node id of grid node (i, j, k) (array-friendly)."""
        nx, ny, _ = self.grid_shape
        return (np.asarray(k) * (ny + 1) + np.asarray(j)) * (nx + 1) + np.asarray(i)

    def lip_inner_nodes(self, *, include_posterior: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Node ids on the inner faces of the upper (y = +t/2) and lower (y = −t/2) lip, strictly
        between the corners (the corner node columns, shared with the tissue beyond, are excluded),
        all depths except z = 0 unless ``include_posterior``. Returns (upper, lower), equal lengths."""
        nx, _, nz = self.grid_shape
        i_l, i_r = self.corner_columns
        i = np.arange(i_l + 1, i_r)
        k = np.arange(0 if include_posterior else 1, nz + 1)
        ii, kk = np.meshgrid(i, k, indexing="ij")
        upper = self.node_id(ii, self.slit_row + 1, kk).ravel()
        lower = self.node_id(ii, self.slit_row, kk).ravel()
        return upper, lower

    def slit_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The slit row's node pairs: every element of the slit row (saliva inside the mouth, tissue
        beyond the corners) joins a lower node (y = −t/2) to the upper node above it (y = +t/2) along
        its four across-row edges.

        Returns:
            pairs: (P, 2) node ids (lower, upper), ordered by node id of the lower node.
            elements: (Z,) ids of the slit-row elements, ascending.
            pair_of: (Z, 4) the pair ids of each element's across-row edges (corners 0-3, 1-2, 4-7, 5-6).
        """
        cached = self.__dict__.get("_slit_pairs")
        if cached is None:
            cached = self._compute_slit_pairs()
            for a in cached:
                a.setflags(write=False)
            object.__setattr__(self, "_slit_pairs", cached)
        return cached

    def _compute_slit_pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        nx, ny, _ = self.grid_shape
        j = (self.elements[:, 0] // (nx + 1)) % (ny + 1)
        elements = np.flatnonzero(j == self.slit_row)
        lo = self.elements[elements][:, [0, 1, 4, 5]]
        up = self.elements[elements][:, [3, 2, 7, 6]]
        key, inverse = np.unique(lo.ravel(), return_inverse=True)
        upper_of = np.empty_like(key)
        upper_of[inverse] = up.ravel()
        return np.stack([key, upper_of], axis=1), elements, inverse.reshape(lo.shape)

    def summary(self) -> str:
        """A few lines describing the mesh."""
        from jaxlips.fem.hexahedra import smallest_edge

        nx, ny, nz = self.grid_shape
        n_s = len(self.saliva_elements)
        cols = len(np.unique(self.saliva_column))
        counts = np.bincount(self.body, minlength=4)
        edge = smallest_edge(self.nodes, self.elements)
        ext = self.nodes.max(0) - self.nodes.min(0)
        mm = 1e3
        return "\n".join(
            [
                f"LipMesh: {self.num_elements} hexahedra ({self.num_elements - n_s} tissue, {n_s} saliva), "
                f"{self.num_nodes} nodes; grid {nx} x {ny} x {nz} cells",
                f"  extent {ext[0] * mm:.1f} x {ext[1] * mm:.1f} x {ext[2] * mm:.1f} mm (x, y, z); "
                f"slab {self.width * mm:.1f} x {self.height * mm:.1f} x {self.depth * mm:.1f} mm",
                f"  mouth {self.mouth_width * mm:.1f} mm corner to corner, {len(self.upper_contour) - 1} columns of "
                f"{(self.x_lines[self.corner_columns[0] + 1] - self.x_lines[self.corner_columns[0]]) * mm:.2f} mm",
                f"  saliva: {cols} columns x {nz} layers, {self.saliva_thickness * mm:.2f} mm thick, covering "
                f"{cols / (len(self.upper_contour) - 1):.1%} of the mouth (asked {self.saliva_fraction:.0%})",
                f"  lips: height {self.lip_height * mm:.1f} mm, bulge {self.lip_bulge * mm:.1f} mm; bodies: "
                f"skin {counts[SKIN]}, upper lip {counts[UPPER_LIP]}, lower lip {counts[LOWER_LIP]}, "
                f"saliva {counts[SALIVA]}",
                f"  fixed nodes {len(self.fixed_nodes)} (posterior z=0 and the 4 side faces); "
                f"front faces {len(self.front_faces)}; shortest edge {edge.min() * mm:.3f} mm",
            ]
        )

    def __repr__(self) -> str:
        return (
            f"LipMesh(elements={self.num_elements}, nodes={self.num_nodes}, "
            f"saliva={len(self.saliva_elements)}, mouth_width={self.mouth_width:.4g} m)"
        )


# ----------------------------------------------------------------------------------------------
# Geometry


def lip_profile(s, lip_height: float, lip_roll: float):
    """Sagittal lip profile f(s) ∈ [0, 1] of the distance s ≥ 0 from the slit face (m).

    It rises from ``lip_roll`` at the slit (s = 0, zero slope) to 1 at s_p = 0.4 · lip_height,
    then falls to 0 at s = lip_height (zero slope at both ends, C¹), and is 0 beyond:

        f = 1 − (1 − lip_roll) sin²(π/2 · (s_p − s)/s_p)        for 0 ≤ s ≤ s_p,
        f = cos²(π/2 · (s − s_p)/(lip_height − s_p))           for s_p ≤ s ≤ lip_height.
    """
    s = np.abs(np.asarray(s, dtype=np.float64))
    sp = _LIP_PEAK * lip_height
    rise = 1.0 - (1.0 - lip_roll) * np.sin(0.5 * np.pi * (sp - np.minimum(s, sp)) / sp) ** 2
    fall = np.cos(0.5 * np.pi * np.clip((s - sp) / (lip_height - sp), 0.0, 1.0)) ** 2
    return np.where(s <= sp, rise, fall)


def mouth_profile(x, reach: float):
    """Fade of the lips along the mouth, g(x) = cos²(π/2 · (x/reach)²) for |x| ≤ reach, 0 beyond:
    1 at the centre, flat there, 0 with zero slope at |x| = reach (= mouth_width/2 + lip_margin)."""
    u = np.clip(np.abs(np.asarray(x, dtype=np.float64)) / reach, 0.0, 1.0)
    return np.cos(0.5 * np.pi * u**2) ** 2


def boundary_faces(elements: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Faces used by exactly one hexahedron.

    Args:
        elements: (E, 8) VTK_HEXAHEDRON connectivity, positively oriented.

    Returns:
        faces (Q, 4) node ids, counter-clockwise seen from outside (outward normal by the right-hand
        rule), and owner (Q,) the element each belongs to. Ordered by element, then local face.
    """
    elements = np.asarray(elements)
    faces = elements[:, _HEX_FACES].reshape(-1, 4)  # (6E, 4)
    owner = np.repeat(np.arange(len(elements)), 6)
    key = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    once = counts[inverse.ravel()] == 1
    return faces[once], owner[once]


def _quad_normals(nodes: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(Q, 3) area-weighted normals (c − a) × (d − b) of quads a b c d."""
    p = nodes[faces]
    return np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])


def _resolve_resolution(resolution, width: float, mouth_width: float) -> Resolution:
    if isinstance(resolution, str):
        if resolution not in RESOLUTIONS:
            raise ValueError(
                f"unknown resolution {resolution!r}: use one of {', '.join(map(repr, RESOLUTIONS))}, "
                "a Resolution, or explicit cell counts (nx, ny, nz)"
            )
        res = RESOLUTIONS[resolution]
    elif isinstance(resolution, Resolution):
        res = resolution
    else:
        try:
            counts = tuple(int(v) for v in resolution)
            if any(c != v for c, v in zip(counts, resolution)):
                raise TypeError
        except (TypeError, ValueError):
            raise ValueError(
                f"resolution must be 'coarse', 'medium', 'paper', a Resolution or integers (nx, ny, nz); "
                f"got {resolution!r}"
            ) from None
        if len(counts) != 3:
            raise ValueError(f"explicit resolution must be three cell counts (nx, ny, nz), got {resolution!r}")
        nx, ny, nz = counts
        if ny < 5 or ny % 2 == 0:
            raise ValueError(
                f"ny must be odd and at least 5 (the slit row plus equal halves of >= 2 rows), got {ny}"
            )
        side = max(1, round(nx * (width - mouth_width) / width / 2))
        res = Resolution(mouth_columns=nx - 2 * side, side_columns=side, half_rows=(ny - 1) // 2, layers=nz)
    if res.mouth_columns < 4:
        raise ValueError(f"the mouth needs at least 4 columns between the corners, got {res.mouth_columns}")
    if res.side_columns < 1:
        raise ValueError(f"side_columns must be >= 1 (tissue joins the lips beyond each corner), got {res.side_columns}")
    if res.half_rows < 2:
        raise ValueError(f"half_rows must be >= 2, got {res.half_rows}")
    if res.layers < 1:
        raise ValueError(f"layers must be >= 1, got {res.layers}")
    if not (math.isfinite(res.row_growth) and res.row_growth >= 1.0):
        raise ValueError(f"row growth must be a finite ratio >= 1, got {res.row_growth}")
    return res


def _saliva_column_count(n_mouth: int, fraction: float) -> int:
    """Saliva columns: the count nearest ``fraction · n_mouth`` with the parity of ``n_mouth`` (so the
    layer is centred), leaving at least one unglued column at each corner when fraction < 1."""
    top = n_mouth if fraction >= 1.0 else n_mouth - 2
    candidates = np.arange(2 - n_mouth % 2, top + 1, 2)
    if candidates.size == 0:
        raise ValueError(f"{n_mouth} mouth columns leave no room for a centred saliva layer")
    target = fraction * n_mouth
    return int(candidates[np.argmin(np.abs(candidates - target) - 1e-9 * candidates)])


def _positive(name: str, value, *, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number (metres), got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name} must be {'non-negative' if allow_zero else 'positive'} and finite, got {value!r}")
    return v


def mouth_mesh(
    resolution="paper",
    *,
    width: float = 0.06,
    height: float = 0.04,
    depth: float = 0.012,
    mouth_width: float = 0.05,
    saliva_thickness: float = 3e-4,
    saliva_fraction: float = 0.92,
    lip_height: float = 0.009,
    lip_bulge: float = 0.004,
    lip_roll: float = 0.5,
    lip_margin: float = 0.002,
) -> LipMesh:
    """Build the procedural mouth mesh (hexahedra only, metres).

    Geometry (defaults in brackets):

    * Tissue slab x ∈ [−width/2, width/2] [60 mm], y ∈ [−height/2, height/2] [40 mm], z ∈ [0, front],
      posterior surface z = 0, front surface z = depth + lip_bulge · g(x) · f(|y| − t/2) with
      depth [12 mm]; g = :func:`mouth_profile` with reach mouth_width/2 + lip_margin [27 mm] and
      f = :func:`lip_profile` (the sagittal lip shape: lip_roll [0.5] of the full bulge at the slit,
      full bulge lip_bulge [4 mm] at 0.4 · lip_height from the slit, nothing beyond lip_height [9 mm]).
      Each node column is split uniformly in z into ``layers`` elements.
    * The mouth line is y = 0, from corner (−mouth_width/2, 0) to (+mouth_width/2, 0) [50 mm]. The slit
      row y ∈ [−t/2, t/2], t = saliva_thickness [0.3 mm, at least 0.3 mm], is one element thick:
      SALIVA over the central saliva_fraction [0.92] of the mouth (a whole, centred number of columns,
      the nearest to saliva_fraction · mouth_columns with at least one unglued column at each corner
      when saliva_fraction < 1), no elements in the remaining columns up to the corners, TISSUE beyond
      the corners. Rows above and below grow geometrically away from the slit (ratio
      ``Resolution.row_growth``, default 1 + 1.6/half_rows) so the grid is finest at the mouth line.
    * Columns: ``mouth_columns`` of uniform width between the corners, ``side_columns`` of uniform width
      from each corner to the slab's side.
    * Resolution: ``"coarse"`` (14+2·1 columns, 4+1+4 rows, 2 layers: 284 elements), ``"medium"``
      (20+2·2, 8+1+8, 3: 1218), ``"paper"`` (30+2·3, 15+1+15, 3: 3342, vs the paper's 3414), a
      :class:`Resolution`, or explicit cell counts (nx, ny, nz) with ny odd (side columns then get
      about the mouth's column width). Void cells are not counted.
    * Bodies: see :class:`LipMesh`. Fixed nodes: the posterior surface and the four side faces.

    Raises:
        ValueError: a bad argument; the message says which and why.
    """
    width = _positive("width", width)
    height = _positive("height", height)
    depth = _positive("depth", depth)
    mouth_width = _positive("mouth_width", mouth_width)
    t = _positive("saliva_thickness", saliva_thickness)
    lip_height = _positive("lip_height", lip_height)
    lip_bulge = _positive("lip_bulge", lip_bulge, allow_zero=True)
    lip_margin = _positive("lip_margin", lip_margin, allow_zero=True)
    if t < MIN_SALIVA_THICKNESS * (1 - 1e-9):
        raise ValueError(
            f"saliva_thickness must be at least 0.3 mm (3e-4 m), got {t:.3g} m: with the time step "
            "dt = 1e-5 s the saliva (K = 191 kPa, mu = 7.7 kPa, rho = 1050 kg/m^3, wave speed 13.8 m/s) "
            "is stable only above ~0.14 mm, and we keep a factor ~2 of margin"
        )
    if not (0.0 < float(saliva_fraction) <= 1.0):
        raise ValueError(f"saliva_fraction must be in (0, 1] (the glued share of the mouth width), got {saliva_fraction!r}")
    saliva_fraction = float(saliva_fraction)
    if not (0.0 <= float(lip_roll) <= 1.0):
        raise ValueError(f"lip_roll must be in [0, 1] (share of the lip bulge kept at the slit), got {lip_roll!r}")
    lip_roll = float(lip_roll)
    if mouth_width >= width:
        raise ValueError(
            f"mouth_width ({mouth_width} m) must be smaller than the slab width ({width} m): "
            "tissue beyond the corners joins the lips"
        )
    if t + 2 * lip_height >= height:
        raise ValueError(
            f"the lips do not fit in the slab: saliva_thickness + 2 lip_height = {t + 2 * lip_height:.4g} m "
            f"must be below height = {height} m"
        )
    res = _resolve_resolution(resolution, width, mouth_width)
    n_m, n_side, n_h, nz = res.mouth_columns, res.side_columns, res.half_rows, res.layers
    nx, ny = n_m + 2 * n_side, 2 * n_h + 1

    # ---- grid lines (exactly symmetric)
    xm = np.linspace(-mouth_width / 2, mouth_width / 2, n_m + 1)
    xs = np.linspace(mouth_width / 2, width / 2, n_side + 1)[1:]
    x_lines = np.concatenate([-xs[::-1], xm, xs])
    x_lines = 0.5 * (x_lines - x_lines[::-1])
    q = res.row_growth
    sizes = q ** np.arange(n_h)
    half = t / 2 + (height / 2 - t / 2) * np.concatenate([[0.0], np.cumsum(sizes) / sizes.sum()])
    half[0], half[-1] = t / 2, height / 2
    y_lines = np.concatenate([-half[::-1], half])
    js = n_h  # slit row; node layers js (y = −t/2) and js + 1 (y = +t/2)
    i_l, i_r = n_side, n_side + n_m  # corner node columns

    # ---- nodes: (i, j, k) -> (k (ny+1) + j)(nx+1) + i
    reach = mouth_width / 2 + lip_margin
    xx, yy = np.meshgrid(x_lines, y_lines)  # (ny+1, nx+1)
    s = np.maximum(np.abs(yy) - t / 2, 0.0)
    front = depth + lip_bulge * mouth_profile(xx, reach) * lip_profile(s, lip_height, lip_roll)
    frac = np.arange(nz + 1) / nz
    nodes = np.stack(
        [
            np.broadcast_to(xx, (nz + 1,) + xx.shape),
            np.broadcast_to(yy, (nz + 1,) + xx.shape),
            frac[:, None, None] * front[None],
        ],
        axis=-1,
    ).reshape(-1, 3)

    def nid(i, j, k):
        return (k * (ny + 1) + j) * (nx + 1) + i

    # ---- cells, void cells removed
    kk, jj, ii = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    ii, jj, kk = ii.ravel(), jj.ravel(), kk.ravel()
    n_s_cols = _saliva_column_count(n_m, saliva_fraction)
    void_each = (n_m - n_s_cols) // 2
    in_mouth = (ii >= i_l) & (ii < i_r)
    is_saliva = (jj == js) & (ii >= i_l + void_each) & (ii < i_r - void_each)
    is_void = (jj == js) & in_mouth & ~is_saliva
    keep = ~is_void
    ii, jj, kk, is_saliva = ii[keep], jj[keep], kk[keep], is_saliva[keep]
    elements = np.stack(
        [
            nid(ii, jj, kk),
            nid(ii + 1, jj, kk),
            nid(ii + 1, jj + 1, kk),
            nid(ii, jj + 1, kk),
            nid(ii, jj, kk + 1),
            nid(ii + 1, jj, kk + 1),
            nid(ii + 1, jj + 1, kk + 1),
            nid(ii, jj + 1, kk + 1),
        ],
        axis=1,
    ).astype(np.int64)
    region = np.where(is_saliva, SALIVA, TISSUE).astype(np.int8)

    # ---- bodies
    xc = 0.5 * (x_lines[ii] + x_lines[ii + 1])
    yc = 0.5 * (y_lines[jj] + y_lines[jj + 1])
    lip_x = np.abs(xc) < reach
    body = np.full(len(elements), SKIN, np.int8)
    body[lip_x & (yc > t / 2) & (yc - t / 2 < lip_height)] = UPPER_LIP
    body[lip_x & (yc < -t / 2) & (-yc - t / 2 < lip_height)] = LOWER_LIP
    body[is_saliva] = SALIVA

    # ---- saliva layer
    sal = np.flatnonzero(is_saliva)
    sal = sal[np.lexsort((kk[sal], ii[sal]))]
    x_e = nodes[elements[sal]]  # (S, 8, 3)
    d_xi = (x_e[:, [1, 2, 5, 6]] - x_e[:, [0, 3, 4, 7]]).sum(1)  # along ξ (x)
    d_zeta = (x_e[:, 4:] - x_e[:, :4]).sum(1)  # along ζ (z)
    normal = np.cross(d_zeta, d_xi)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    position = x_e[:, :, 0].mean(1) / (mouth_width / 2)
    column = (ii[sal] - i_l).astype(np.int64)

    # ---- contours, corners
    cols = np.arange(i_l, i_r + 1)
    upper = nid(cols, js + 1, nz).astype(np.int64)
    lower = nid(cols, js, nz).astype(np.int64)
    corners = 0.5 * (nodes[upper[[0, -1]]] + nodes[lower[[0, -1]]])

    # ---- constrained nodes
    gk, gj, gi = np.meshgrid(np.arange(nz + 1), np.arange(ny + 1), np.arange(nx + 1), indexing="ij")
    gi, gj, gk = gi.ravel(), gj.ravel(), gk.ravel()  # in node-id order
    posterior = np.flatnonzero(gk == 0)
    border = np.flatnonzero((gi == 0) | (gi == nx) | (gj == 0) | (gj == ny))
    fixed = np.union1d(posterior, border)

    # ---- front faces
    faces, owner = boundary_faces(elements)
    n = _quad_normals(nodes, faces)
    facing = n[:, 2] > 1e-9 * np.linalg.norm(n, axis=1)
    faces, owner = faces[facing], owner[facing]

    return LipMesh(
        nodes=nodes,
        elements=elements,
        region=region,
        body=body,
        fixed_nodes=fixed.astype(np.int64),
        posterior_nodes=posterior.astype(np.int64),
        border_nodes=border.astype(np.int64),
        saliva_elements=sal.astype(np.int64),
        saliva_normal=normal,
        saliva_position=position,
        saliva_column=column,
        corners=corners,
        upper_contour=upper,
        lower_contour=lower,
        front_faces=faces.astype(np.int64),
        front_face_element=owner.astype(np.int64),
        front_face_body=body[owner],
        x_lines=x_lines,
        y_lines=y_lines,
        grid_shape=(nx, ny, nz),
        slit_row=js,
        corner_columns=(i_l, i_r),
        width=width,
        height=height,
        depth=depth,
        saliva_thickness=t,
        saliva_fraction=saliva_fraction,
        lip_height=lip_height,
        lip_bulge=lip_bulge,
        lip_roll=lip_roll,
        lip_margin=lip_margin,
        resolution=res,
    )
