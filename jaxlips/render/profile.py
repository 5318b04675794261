"""The soft metrics along the frontal gap profile (JAX, differentiable): :func:`profile_metrics`.

Between mouth corners, the inner lip boundaries seen from the front are the front edges of the upper
and lower lip's inner faces (``LipMesh.upper_contour`` / ``lower_contour``). Per contour segment c
(between entries c, c+1): gap h_c = mean of y_upper − y_lower at its ends, length Δx_c, and the
saliva strand across it, intact_c = 1 − damage of its front-most saliva element, the one a camera
sees (0 where there is no saliva). Each segment is sampled at ``subdivide`` points along the
straight lines between its contour nodes, and at each sample ``open = S((h − h_vis + τ)/2τ) ·
S((d − 0.3)/0.4)`` with d = 1 − intact and S the C² smooth step 6x⁵ − 15x⁴ + 10x³ clamped to [0, 1]
(h_vis: :data:`~jaxlips.lips.constants.VISIBLE_GAP`, the smallest gap a camera and the analysis'
median blur still resolve: with the ramp [h_vis − τ, h_vis + τ] = [0.4, 0.6] mm the soft widths of
the three presets' hard renders agree best with the analysis, max error on resolved frames
0.6 / 0.8 / 0.6 % of W against 3.9 / 1.0 / 0.8 % with h_vis = 0.4 mm; τ the half-width of the
transition), area = Σ Δx · h · open, width = Σ Δx · open (a smooth extent: the summed length of
open samples, exact for a contiguous opening as τ → 0 and subdivide → ∞; its bias for finite τ is
the ramp's width, and ∫S = ½ makes it symmetric about h_vis) and height = a smooth maximum
t·log(1 + Σ(e^{h·open/t} − 1)) at t = τ/10 (bias ≤ t·log k for k near-equal samples, below 0.1 % of
W). Touching lips (h = the rest gap, the saliva thickness, ≤ h_vis − τ) have weight exactly 0. The
weight and its derivative vanish exactly where a sample joins or leaves an opening, so the metrics
of an opening are C¹ in the state: the openings the metrics sum over are the runs of samples of
non-zero weight, and the largest (by area) is chosen with a hard argmax (a legitimate jump only
where two openings merge or tie). The number of openings is read off the state as a camera would
see it: runs of samples with ``h > h_vis`` and a broken strand (intact < ½); it is not
differentiated. Its smooth twin ``soft_count`` (for a fit's residual, where the number of openings
carries the signal: two, then one at a merge) is the total rise of the open weight along the mouth
line, ½ Σ |Δ open| over the samples padded with a closed one at each corner, with the smooth
|Δ| ≈ √(Δ² + ε²) − ε (:data:`COUNT_EPSILON`): an opening whose weight rises to 1 and falls back counts
1, a bridge that is only partly closed counts the part of the rise after it, and the count is C¹ in
the state wherever the open weight is (tests/render/test_render.py checks its JVP).

Every metric is normalised by the natural mouth width W (corner to corner at rest): area by W².
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxlips.lips.constants import VISIBLE_GAP
from jaxlips.render.outline import MouthOutline, segments

__all__ = ["PROFILE_METRICS", "COUNT_EPSILON", "profile_metrics", "smootherstep"]

#: The names :func:`profile_metrics` returns, per frame.
PROFILE_METRICS = ("count", "area", "width", "height", "total_area", "total_width", "soft_count")
#: ε of the smooth count's |Δ| ≈ √(Δ² + ε²) − ε (open-weight units): a rise of the weight spread over
#: k samples counts at most k·ε short of 1; flat stretches count exactly 0
COUNT_EPSILON = 1e-3



@eqx.filter_jit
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
        largest opening, ``total_area``, ``total_width``, ``soft_count`` (the smooth count); lengths
        over W, areas over W².
    """
    positions = jnp.asarray(positions)
    damage = None if damage is None else jnp.asarray(damage, positions.dtype)
    gap, dx, intact = segments(outline, positions, damage, subdivide)
    free = 1.0 - intact
    # open weight: C² smooth steps with compact support, in the gap over [h_vis − τ, h_vis + τ] and in
    # the strand's damage over [0.3, 0.7]; a sample's weight and its derivative are exactly zero
    # where it joins or leaves an opening, so the metrics are C¹ in the state (no jumps)
    open_soft = smootherstep((gap - (visible_gap - tau)) / (2.0 * tau)) * smootherstep((free - 0.3) / 0.4)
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
    rise = jnp.diff(jnp.pad(open_soft, 1))
    soft_count = 0.5 * jnp.sum(jnp.sqrt(rise**2 + COUNT_EPSILON**2) - COUNT_EPSILON)
    w = outline.mouth_width
    return {
        "count": count.astype(positions.dtype),
        "area": jnp.where(any_open, run_area[best], 0.0) / w**2,
        "width": jnp.where(any_open, run_width[best], 0.0) / w,
        "height": height / w,
        "total_area": jnp.sum(area_seg) / w**2,
        "total_width": jnp.sum(width_seg) / w,
        "soft_count": soft_count,
    }


def smootherstep(x: Array) -> Array:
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
