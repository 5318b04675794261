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

__all__ = ["MEASUREMENT_INSET_PX", "measured", "soft_curves"]


#: What the analysis loses of an opening, in pixels of its work image (area: per unit of opening
#: width), measured by ``benchmarks/calibrate_soft_metrics.py`` over 98 frames of smooth renders
#: (coarse mesh, 240 and 480 px mouths, single/double/non-sticky, h_vis = 0.5 mm): medians
#: (quartiles) area −0.99 (−1.05/−0.89) px, width −0.88 (−2.17/−0.09) px, height −0.95 (−1.39/−0.69) px.
MEASUREMENT_INSET_PX = {"area": 0.99, "width": 0.88, "height": 0.95}


def measured(curves: Array, work_width: float) -> Array:
    """The measurement model: soft curves (3, F) (area, width, height) → what the analysis would
    measure at ``work_width`` px (see the module docstring)."""
    area, width, height = curves
    px = 1.0 / work_width

    def shrink(x, d):
        return x - d * (1.0 - jnp.exp(-x / d))

    return jnp.stack([
        shrink(area, MEASUREMENT_INSET_PX["area"] * px * jnp.maximum(width, 1e-3)),
        shrink(width, MEASUREMENT_INSET_PX["width"] * px),
        shrink(height, MEASUREMENT_INSET_PX["height"] * px),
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
