"""Rendering the simulated mouth, hard (what a camera sees) and soft (what the fitter differentiates).

Camera: orthographic and frontal, looking along −z (the mesh's x to the right, y up). A pixel
(column c, row r) of a :class:`Camera` covers x ∈ x0 + [c, c+1)·s, y ∈ y0 − [r, r+1)·s.

Hard render (:func:`render_frame`, NumPy + OpenCV, not differentiable): the front faces of skin, lips
and *intact* saliva (damage < ½) are filled far to near with Lambert shading in skin / lip / saliva
tones; wherever no face projects (the opening between the parted lips) the dark mouth cavity shows.

Soft metrics (JAX, differentiable), two paths that agree:

* :func:`profile_metrics` — the frontal **gap profile**. Between mouth corners, the inner lip
  boundaries seen from the front are the front edges of the upper and lower lip's inner faces
  (``LipMesh.upper_contour`` / ``lower_contour``). Per contour segment c (between entries c, c+1):
  gap h_c = mean of y_upper − y_lower at its ends, length Δx_c, and the saliva strand across it,
  intact_c = 1 − damage of its front-most saliva element, the one a camera sees (0 where there is no saliva). Each segment is
  sampled at ``subdivide`` points along the straight lines between its contour nodes, and at each
  sample ``open = S((h − h_vis + τ)/2τ) · S((d − 0.3)/0.4)`` with d = 1 − intact and S the C² smooth
  step 6x⁵ − 15x⁴ + 10x³ clamped to [0, 1] (h_vis: the smallest gap a camera and the analysis' median
  blur still resolve; τ the half-width of the transition), area = Σ Δx · h · open, width = Σ Δx · open
  (a smooth extent: the summed length of open samples, exact for a contiguous opening as τ → 0 and
  subdivide → ∞; its bias for finite τ is the ramp's width, and ∫S = ½ makes it symmetric about h_vis)
  and height = a smooth maximum t·log(1 + Σ(e^{h·open/t} − 1)) at t = τ/10 (bias ≤ t·log k for k
  near-equal samples, below 0.1 % of W). Touching lips (h = the rest gap, the saliva thickness,
  ≤ h_vis − τ) have weight exactly 0. The weight and its derivative vanish exactly where a sample joins
  or leaves an opening, so the metrics of an opening are C¹ in the state: the openings the metrics
  sum over are the runs of samples of non-zero weight, and the largest (by area) is chosen with a hard
  argmax (a legitimate jump only where two openings merge or tie). The number of openings is read off
  the state as a camera would see it: runs of samples with ``h > h_vis`` and a broken strand
  (intact < ½); it is not differentiated.
* :func:`raster_mask` / :func:`raster_metrics` — a **soft silhouette** on a pixel grid cropped to
  the mouth, SoftRas-style: coverage of each body is a sigmoid of the signed distance (in pixels,
  sharpness σ) to that body's *boundary* edges only. Near the mouth the tissue (upper lip, lower lip
  and skin, one connected body) has the opening polygon (upper contour left→right, lower contour
  back) as its boundary, and each intact saliva strand its front quad; opening = not covered by any.

Every metric is normalised by the natural mouth width W (corner to corner at rest): area by W².
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .errors import JaxlipsError
from .io.atomic import atomic_path
from .mesh import LOWER_LIP, SALIVA, SKIN, UPPER_LIP, LipMesh

__all__ = [
    "VISIBLE_GAP",
    "Camera",
    "MouthOutline",
    "render_frame",
    "render_frames",
    "write_video",
    "natural_box",
    "profile_metrics",
    "raster_mask",
    "raster_metrics",
    "METRICS",
]

#: Names of the per-frame metrics returned by :func:`profile_metrics` and :func:`raster_metrics`.
METRICS = ("count", "area", "width", "height", "total_area", "total_width")

# BGR base colours (OpenCV order)
_COLOURS = {
    SKIN: np.array([120.0, 160.0, 215.0]),
    UPPER_LIP: np.array([95.0, 90.0, 185.0]),
    LOWER_LIP: np.array([95.0, 90.0, 185.0]),
    SALIVA: np.array([205.0, 200.0, 225.0]),
}
_CAVITY = (30, 18, 35)
_LIGHT = np.array([0.25, 0.45, 1.0]) / np.linalg.norm([0.25, 0.45, 1.0])


@dataclass(frozen=True)
class Camera:
    """Orthographic frontal camera: pixel size ``pixel`` (m), image ``width`` × ``height`` pixels,
    top-left corner of the image at (x0, y0) (m)."""

    x0: float
    y0: float
    pixel: float
    width: int
    height: int

    @staticmethod
    def around_mouth(mesh: LipMesh, mouth_px: int = 480, *, span_x: float = 1.16, span_y: float = 0.6) -> "Camera":
        """Centred on the mouth, which is ``mouth_px`` pixels wide; the view is ``span_x`` mouth
        widths wide and ``span_y`` tall (defaults stay inside the default 60 × 40 mm slab)."""
        if mouth_px < 16:
            raise ValueError(f"mouth_px must be at least 16, got {mouth_px}")
        w = mesh.mouth_width
        pixel = w / mouth_px
        width = int(round(span_x * mouth_px / 2)) * 2
        height = int(round(span_y * mouth_px / 2)) * 2
        cx = float(mesh.corners[:, 0].mean())
        cy = float(mesh.corners[:, 1].mean())
        return Camera(x0=cx - width * pixel / 2, y0=cy + height * pixel / 2, pixel=pixel, width=width, height=height)

    def project(self, xy: np.ndarray) -> np.ndarray:
        """(…, 2+) metres → (…, 2) pixel coordinates (column, row), continuous."""
        xy = np.asarray(xy)
        return np.stack([(xy[..., 0] - self.x0) / self.pixel, (self.y0 - xy[..., 1]) / self.pixel], axis=-1)

    def pixel_centres(self) -> np.ndarray:
        """(height, width, 2) x, y (m) of every pixel centre."""
        c = self.x0 + (np.arange(self.width) + 0.5) * self.pixel
        r = self.y0 - (np.arange(self.height) + 0.5) * self.pixel
        xx, yy = np.meshgrid(c, r)
        return np.stack([xx, yy], axis=-1)


def natural_box(mesh: LipMesh, camera: Camera, *, half_height: float = 0.3) -> tuple[int, int, int, int]:
    """The mouth's natural box ``(x, y, w, h)`` in pixels: its left and right edges on the mouth
    corners at rest (w = the natural mouth width in pixels), ``half_height`` mouth widths above and
    below the mouth line, clipped to the image."""
    (cl, rl), (cr, rr) = camera.project(mesh.corners)
    x = int(round(cl))
    w = int(round(cr)) - x
    half = half_height * w
    y = max(0, int(round((rl + rr) / 2 - half)))
    h = min(camera.height, int(round((rl + rr) / 2 + half))) - y
    return x, y, w, h


# ----------------------------------------------------------------------------------------------
# Hard render


def _saliva_index_of_faces(mesh: LipMesh) -> np.ndarray:
    """(Q,) index into ``saliva_elements`` of each front face, −1 for tissue faces."""
    lookup = np.full(mesh.num_elements, -1)
    lookup[mesh.saliva_elements] = np.arange(len(mesh.saliva_elements))
    return lookup[mesh.front_face_element]


def render_frame(
    mesh: LipMesh,
    positions: ArrayLike,
    damage: ArrayLike | None = None,
    camera: Camera | None = None,
    *,
    _face_saliva: np.ndarray | None = None,
) -> np.ndarray:
    """Render one frame: (height, width, 3) uint8 BGR image.

    Args:
        mesh: the mouth mesh.
        positions: (N, 3) deformed node positions (m).
        damage: (S,) saliva damage in [0, 1]; strands with damage ≥ ½ are not drawn (default: intact).
        camera: default :meth:`Camera.around_mouth`.
    """
    import cv2

    camera = camera or Camera.around_mouth(mesh)
    x = np.asarray(positions, dtype=np.float64)
    if x.shape != (mesh.num_nodes, 3):
        raise ValueError(f"positions must have shape ({mesh.num_nodes}, 3), got {x.shape}")
    face_saliva = _saliva_index_of_faces(mesh) if _face_saliva is None else _face_saliva
    keep = np.ones(len(mesh.front_faces), bool)
    if damage is not None:
        d = np.asarray(damage)
        keep &= ~((face_saliva >= 0) & (d[np.maximum(face_saliva, 0)] >= 0.5))
    faces = mesh.front_faces[keep]
    bodies = mesh.front_face_body[keep]
    quads = x[faces]  # (Q, 4, 3)
    normal = np.cross(quads[:, 2] - quads[:, 0], quads[:, 3] - quads[:, 1])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
    shade = 0.35 + 0.65 * np.clip(normal @ _LIGHT, 0.0, 1.0)
    order = np.argsort(quads[:, :, 2].mean(axis=1), kind="stable")  # far first (painter's algorithm)
    img = np.empty((camera.height, camera.width, 3), np.uint8)
    img[:] = _CAVITY
    shift = 4
    pts = np.round(camera.project(quads) * (1 << shift)).astype(np.int32)
    for q in order:
        colour = tuple(float(c) for c in np.clip(_COLOURS[int(bodies[q])] * shade[q], 0, 255))
        cv2.fillConvexPoly(img, pts[q], colour, lineType=cv2.LINE_8, shift=shift)
    return img


def render_frames(
    mesh: LipMesh, positions: ArrayLike, damage: ArrayLike | None = None, camera: Camera | None = None
) -> Iterable[np.ndarray]:
    """Yield :func:`render_frame` for each frame of (F, N, 3) positions and (F, S) damage."""
    camera = camera or Camera.around_mouth(mesh)
    face_saliva = _saliva_index_of_faces(mesh)
    positions = np.asarray(positions)
    for f in range(len(positions)):
        d = None if damage is None else np.asarray(damage[f])
        yield render_frame(mesh, positions[f], d, camera, _face_saliva=face_saliva)


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float) -> int:
    """Write BGR frames to a video file with OpenCV (MP4, ``mp4v``), atomically. Returns the count."""
    import cv2

    path = Path(path)
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    writer = None
    count = 0
    with atomic_path(path, suffix=path.suffix or ".mp4") as tmp:
        try:
            for frame in frames:
                if writer is None:
                    h, w = frame.shape[:2]
                    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
                    if not writer.isOpened():
                        raise JaxlipsError(f"OpenCV cannot write a video to {path} (codec mp4v)")
                writer.write(np.ascontiguousarray(frame))
                count += 1
            if writer is None:
                raise JaxlipsError("no frames to write")
        finally:
            if writer is not None:
                writer.release()
    return count


# ----------------------------------------------------------------------------------------------
# Soft metrics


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


def _segments(outline: MouthOutline, positions: Array, damage: Array | None, subdivide: int = 1):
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


VISIBLE_GAP = 5e-4
"""Default h_vis (m) of :func:`profile_metrics`: with the ramp [h_vis − τ, h_vis + τ] = [0.4, 0.6] mm the
soft widths of the three presets' hard renders agree best with the analysis (max error on resolved
frames 0.6 / 0.8 / 0.6 % of W against 3.9 / 1.0 / 0.8 % with h_vis = 0.4 mm)."""


def profile_metrics(
    outline: MouthOutline,
    positions: Float[ArrayLike, "N 3"],
    damage: Float[ArrayLike, "S"] | None = None,
    *,
    tau: float = 1e-4,
    visible_gap: float = VISIBLE_GAP,
    subdivide: int = 8,
) -> dict[str, Array]:
    """Soft opening metrics of one frame from the gap profile (see the module docstring).

    Args:
        outline: :meth:`MouthOutline.of` the mesh.
        positions: (N, 3) deformed node positions (m).
        damage: (S,) saliva damage (default: all intact).
        tau: half-width (m) of the open weight's ramp in the gap (the smooth maximum uses τ/10).
        visible_gap: gap (m) above which a sample counts as visibly open (the middle of the ramp).
        subdivide: sub-segments per contour segment (the resolution of an opening's ends).

    Returns:
        dict of scalars: ``count`` (openings, from the state), ``area``/``width``/``height`` of the
        largest opening, ``total_area``, ``total_width``; lengths over W, areas over W².
    """
    positions = jnp.asarray(positions)
    damage = None if damage is None else jnp.asarray(damage, positions.dtype)
    gap, dx, intact = _segments(outline, positions, damage, subdivide)
    free = 1.0 - intact
    # open weight: C² smooth steps with compact support, in the gap over [h_vis − τ, h_vis + τ] and in
    # the strand's damage over [0.3, 0.7]; a sample's weight and its derivative are exactly zero
    # where it joins or leaves an opening, so the metrics are C¹ in the state (no jumps)
    open_soft = _smootherstep((gap - (visible_gap - tau)) / (2.0 * tau)) * _smootherstep((free - 0.3) / 0.4)
    area_seg = dx * gap * open_soft
    width_seg = dx * open_soft
    # openings for the metrics: runs of samples with non-zero weight
    member = jax.lax.stop_gradient((gap > visible_gap - tau) & (free > 0.3))
    run = _runs(member)
    n_seg = gap.shape[0]
    seg_id = jnp.where(run >= 0, run, n_seg)  # closed samples go to a dump bucket
    run_area = jax.ops.segment_sum(area_seg, seg_id, num_segments=n_seg + 1)[:n_seg]
    run_width = jax.ops.segment_sum(width_seg, seg_id, num_segments=n_seg + 1)[:n_seg]
    # the count, as a camera sees it: runs of visibly open samples (gap > h_vis, strand broken)
    visible = jax.lax.stop_gradient((gap > visible_gap) & (free > 0.5))
    count = jnp.sum(visible & ~jnp.concatenate([jnp.zeros(1, bool), visible[:-1]]))
    any_open = jnp.any(member)
    best = jnp.argmax(run_area)
    in_best = (run == best) & any_open
    height = _smooth_max(jnp.where(in_best, gap * open_soft, 0.0), 0.1 * tau)
    w = outline.mouth_width
    return {
        "count": count.astype(positions.dtype),
        "area": jnp.where(any_open, run_area[best], 0.0) / w**2,
        "width": jnp.where(any_open, run_width[best], 0.0) / w,
        "height": height / w,
        "total_area": jnp.sum(area_seg) / w**2,
        "total_width": jnp.sum(width_seg) / w,
    }


def _smootherstep(x: Array) -> Array:
    """6x⁵ − 15x⁴ + 10x³ on [0, 1], 0 below, 1 above: C², flat at both ends."""
    x = jnp.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def _runs(mask: Array) -> Array:
    """Index of the run of consecutive True entries each entry belongs to (0, 1, …), −1 where False."""
    starts = mask & ~jnp.concatenate([jnp.zeros(1, bool), mask[:-1]])
    return jnp.where(mask, jnp.cumsum(starts) - 1, -1)


def _smooth_max(h: Array, t: float) -> Array:
    """Smooth maximum of non-negative h: t·log(1 + Σ (e^{h/t} − 1)). Entries at 0 add nothing (so
    samples joining with h = 0 change nothing), the value is 0 when all are 0, and it exceeds the
    maximum by at most t·log k for k near-equal entries."""
    m = jax.lax.stop_gradient(jnp.max(h)) / t  # the value does not depend on m
    return t * (m + jnp.log(jnp.exp(-m) + jnp.sum(jnp.exp(h / t - m) - jnp.exp(-m))))


def _segment_distance(p: Array, a: Array, b: Array) -> Array:
    """Distance from points p (P, 2) to segments a→b (K, 2): (P, K)."""
    ab = b - a
    ap = p[:, None, :] - a[None]
    t = jnp.clip(jnp.sum(ap * ab[None], -1) / jnp.maximum(jnp.sum(ab * ab, -1), 1e-30)[None], 0.0, 1.0)
    d = ap - t[..., None] * ab[None]
    sq = jnp.sum(d * d, -1)
    safe = jnp.where(sq > 0, sq, 1.0)  # double-where: no NaN gradient at 0
    return jnp.where(sq > 0, jnp.sqrt(safe), 0.0)


def _inside(p: Array, a: Array, b: Array) -> Array:
    """Even-odd test of points (P, 2) against closed polygons given by edges a→b (K, 2)."""
    ya, yb = a[None, :, 1], b[None, :, 1]
    py, px = p[:, None, 1], p[:, None, 0]
    crosses = (ya > py) != (yb > py)
    x_at = a[None, :, 0] + (py - ya) * (b[None, :, 0] - a[None, :, 0]) / jnp.where(yb != ya, yb - ya, 1.0)
    return (jnp.sum(crosses & (px < x_at), axis=-1) % 2) == 1


def _signed_distance(p: Array, poly: Array) -> Array:
    """Signed distance (positive inside) from points (P, 2) to a closed polygon (K, 2)."""
    a, b = poly, jnp.roll(poly, -1, axis=0)
    d = jnp.min(_segment_distance(p, a, b), axis=-1)
    return jnp.where(_inside(p, a, b), d, -d)


def raster_mask(
    outline: MouthOutline,
    positions: Float[ArrayLike, "N 3"],
    damage: Float[ArrayLike, "S"] | None,
    pixels: Float[ArrayLike, "P 2"],
    pixel_size: float,
    *,
    sharpness: float = 1.0,
) -> Float[Array, "P"]:
    """Soft opening mask in [0, 1] at pixel centres (P, 2) (m): the opening polygon's coverage
    σ(sd/σ) times Π over saliva strands of (1 − intact_k σ(sd_k/σ)), sd in pixels, σ = ``sharpness``
    pixels (smaller is sharper)."""
    positions = jnp.asarray(positions)
    pixels = jnp.asarray(pixels, positions.dtype)
    up = positions[outline.upper, :2]
    lo = positions[outline.lower, :2]
    poly = jnp.concatenate([up, lo[::-1]], axis=0)
    sd = _signed_distance(pixels, poly) / pixel_size
    mask = jax.nn.sigmoid(sd / sharpness)
    _, _, intact = _segments(outline, positions, None if damage is None else jnp.asarray(damage, positions.dtype))
    quads = jnp.stack([up[:-1], up[1:], lo[1:], lo[:-1]], axis=1)  # (C−1, 4, 2)
    sd_q = jax.vmap(lambda q: _signed_distance(pixels, q))(quads) / pixel_size  # (C−1, P)
    cover = intact[:, None] * jax.nn.sigmoid(sd_q / sharpness)
    return mask * jnp.prod(1.0 - cover, axis=0)


def raster_metrics(
    outline: MouthOutline,
    positions: Float[ArrayLike, "N 3"],
    damage: Float[ArrayLike, "S"] | None,
    camera: Camera,
    *,
    sharpness: float = 1.0,
) -> dict[str, Array]:
    """Total opening area, width and height from :func:`raster_mask` on ``camera``'s grid.

    Width and height are smooth extents: the summed occupancy of the pixel columns (rows), a column's
    occupancy being its largest mask value. Across a sharp edge the sigmoid's deficit inside and
    excess outside cancel, so the extent is unbiased to first order (a product "soft OR" over the
    column is not: its tails add up over many pixels). Lengths over W, area over W².
    """
    pix = jnp.asarray(camera.pixel_centres().reshape(-1, 2))
    m = raster_mask(outline, positions, damage, pix, camera.pixel, sharpness=sharpness)
    m = m.reshape(camera.height, camera.width)
    col = jnp.max(m, axis=0)  # occupancy of each pixel column
    row = jnp.max(m, axis=1)
    w = outline.mouth_width
    s = camera.pixel
    return {
        "total_area": jnp.sum(m) * s * s / w**2,
        "total_width": jnp.sum(col) * s / w,
        "total_height": jnp.sum(row) * s / w,
    }
