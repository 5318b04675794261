"""The measurement model: what the analysis would measure of a simulated opening.

The analysis sees an opening slightly smaller than the soft metrics' geometric gap — about a pixel of
its work image (``Target.work_width``) in height and in width (thresholded, median-blurred edges;
``benchmarks/calibrate_soft_metrics.py`` measures it on hard renders: :data:`MEASUREMENT_INSET_PX`).
The simulated curves are passed through ``x ↦ x − d (1 − exp(−x/d))`` with d the inset in metric
units (≈ x − d for openings larger than d, smoothly 0 for closed lips), so a fit compares like with
like at any video resolution. :func:`soft_curves` gives a simulation's soft metrics as the
:class:`analysis.Curves` the analysis writes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

__all__ = ["MEASUREMENT_INSET_PX", "LIPS_INSET_PX", "inset_px", "measured", "soft_curves"]


#: What the analysis loses of an opening, in pixels of its work image (area: per unit of opening
#: width), measured by ``benchmarks/calibrate_soft_metrics.py`` over 98 frames of smooth renders
#: (coarse mesh, 240 and 480 px mouths, single/double/non-sticky, h_vis = 0.5 mm): medians
#: (quartiles) area −0.99 (−1.05/−0.89) px, width −0.88 (−2.17/−0.09) px, height −0.95 (−1.39/−0.69) px.
MEASUREMENT_INSET_PX = {"area": 0.99, "width": 0.88, "height": 0.95}


#: The same for the inner-lip method (``--method lips``, the analysis' default), which finds the lip
#: edges on the image at its own resolution, so its loss in work pixels depends on the mouth's size:
#: ``benchmarks/calibrate_soft_metrics.py --lips`` (coarse mesh, single/non-sticky runs, 45 frames a
#: size), medians by mouth width in pixels. At 480 px (``jaxlips simulate --video``'s renders) the
#: threshold's insets made the fitted mouth's openings ~2.5 % smaller than the analysis measured them:
#: a render of (glue, evaporation) = (0.06, 120 /s) had 2.2x the loss of a wrong (0.072, 160) with them,
#: 0.63x with these.
LIPS_INSET_PX = {240: {"area": 1.06, "width": 1.21, "height": 1.34}, 480: {"area": 0.17, "width": 0.88, "height": 0.54}}
#: the smallest inset (work px) of the model: ``shrink`` needs d > 0
_MIN_INSET_PX = 0.05


def inset_px(method: str | None, mouth_px: float | None) -> tuple[float, float, float]:
    """(area, width, height) insets in work pixels for curves measured by ``method`` (``"lips"``, or
    the threshold: :data:`MEASUREMENT_INSET_PX`, also for an unknown method) on a mouth ``mouth_px``
    wide: :data:`LIPS_INSET_PX` interpolated linearly in the size, held beyond its ends."""
    metrics = ("area", "width", "height")
    if method != "lips":
        return tuple(float(MEASUREMENT_INSET_PX[m]) for m in metrics)
    sizes = sorted(LIPS_INSET_PX)
    px = float(mouth_px) if mouth_px is not None and np.isfinite(mouth_px) and mouth_px > 0 else float(sizes[0])
    return tuple(max(_MIN_INSET_PX, float(np.interp(px, sizes, [LIPS_INSET_PX[s][m] for s in sizes]))) for m in metrics)


def measured(curves: Array, work_width: float, insets=None) -> Array:
    """The measurement model: soft curves (3, F) (area, width, height) → what the analysis would
    measure at ``work_width`` px, ``insets`` (3,) work pixels (default :data:`MEASUREMENT_INSET_PX`;
    see the module docstring and :func:`inset_px`)."""
    area, width, height = curves
    px = 1.0 / work_width
    d = inset_px(None, None) if insets is None else insets

    def shrink(x, d):
        return x - d * (1.0 - jnp.exp(-x / d))

    return jnp.stack([
        shrink(area, d[0] * px * jnp.maximum(width, 1e-3)),
        shrink(width, d[1] * px),
        shrink(height, d[2] * px),
    ])


def soft_curves(mesh, positions, damage, time):
    """:class:`analysis.Curves` of the soft profile metrics, one row per frame (jit + vmap over frames)."""
    from analysis import Curves
    from jaxlips.render.outline import MouthOutline
    from jaxlips.render.profile import profile_metrics

    outline = MouthOutline.of(mesh)
    f = jax.jit(jax.vmap(lambda x, d: profile_metrics(outline, x, d)))
    m = {k: np.asarray(v, dtype=float) for k, v in f(jnp.asarray(positions), jnp.asarray(damage)).items()}
    n = len(time)
    return Curves(
        frame=np.arange(n, dtype=np.int64),
        t=np.asarray(time, float),
        count=np.rint(m["count"]).astype(np.int64),
        area=m["area"],
        width=m["width"],
        height=m["height"],
        total_area=m["total_area"],
        mouth_width_px=float("nan"),
        info={"source": "jaxlips.render.profile.profile_metrics (soft)"},
    )
