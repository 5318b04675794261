"""A soft silhouette of the opening on a pixel grid (JAX, differentiable), SoftRas-style.

Coverage of each body is a sigmoid of the signed distance (in pixels, sharpness σ) to that body's
*boundary* edges only. Near the mouth the tissue (upper lip, lower lip and skin, one connected body)
has the opening polygon (upper contour left→right, lower contour back) as its boundary, and each
intact saliva strand its front quad; opening = not covered by any. :func:`raster_metrics` returns
:data:`RASTER_METRICS` (the totals over every opening), normalised by the mouth width W (area by W²).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxlips.render.camera import Camera
from jaxlips.render.outline import MouthOutline, segments

__all__ = ["RASTER_METRICS", "raster_mask", "raster_metrics"]

#: The names :func:`raster_metrics` returns.
RASTER_METRICS = ("total_area", "total_width", "total_height")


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


@eqx.filter_jit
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
    _, _, intact = segments(outline, positions, None if damage is None else jnp.asarray(damage, positions.dtype))
    quads = jnp.stack([up[:-1], up[1:], lo[1:], lo[:-1]], axis=1)  # (C−1, 4, 2)
    sd_q = jax.vmap(lambda q: _signed_distance(pixels, q))(quads) / pixel_size  # (C−1, P)
    cover = intact[:, None] * jax.nn.sigmoid(sd_q / sharpness)
    return mask * jnp.prod(1.0 - cover, axis=0)


@eqx.filter_jit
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
