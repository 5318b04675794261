"""The measurement model: what the analysis would measure of a simulated opening.

The analysis sees an opening slightly smaller than the soft metrics' geometric gap — about a pixel of
its work image (``Target.work_width``) in height and in width (thresholded, median-blurred edges;
``benchmarks/calibrate_soft_metrics.py`` measures it on hard renders: :data:`MEASUREMENT_INSET_PX`).
The simulated curves are passed through ``x ↦ x − d (1 − exp(−x/d))`` with d the inset in metric
units (≈ x − d for openings larger than d, smoothly 0 for closed lips), so a fit compares like with
like at any video resolution. A slit a couple of work pixels high is not seen at all (the median
blur erases it) and the thin ends of a closing opening go first, while the soft width keeps the whole
stretch wider than the visible gap: the width and area are scaled by a gate of the measured height,
:func:`slit_gate` (calibrated per method and mouth size, :data:`SLIT_GATE_PX`). Without it, a
synthetic whole clip (3 closures) had 0.135 of its 0.148 data loss at the truth in 5 closing frames,
where the model saw a slit ~0.3 W wide that the analysis did not (the fit then moved 26 % from the
truth in glue to lower it); with it 0.022. :func:`soft_curves` gives a simulation's soft metrics as the
:class:`analysis.Curves` the analysis writes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

__all__ = ["MEASUREMENT_INSET_PX", "LIPS_INSET_PX", "SLIT_GATE_PX", "inset_px", "gate_px", "measured", "slit_gate",
           "soft_curves"]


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


#: The slit gate's (H₀, S) in work px (:func:`slit_gate`) by method and mouth width (px), fitted by
#: ``benchmarks/calibrate_slit_gate.py`` (coarse mesh, 120 fps renders of two open/close cycles, sticky
#: and non-sticky; the frames where the model sees one opening below 10 work px): threshold 240 px
#: (2.25, 0.60), rms 0.087 of the width ratio over 44 frames (measured/model width 0 below 2 px, 0.72
#: at 2–4 px, 0.93 at 4–6 px); 480 px (0.35, 0.70), rms 0.025 (the analysis works at half the image's
#: resolution there and keeps thinner slits); the inner-lip method 240 px (1.95, 0.60), rms 0.089; at
#: 480 px it measures thin slits wider than the model, not narrower (ratio 1.06–1.3): no gate there
#: (H₀ = 0, S = 0.2 px: g > 0.99 above 1 px).
SLIT_GATE_PX = {
    "threshold": {240: (2.25, 0.60), 480: (0.35, 0.70)},
    "lips": {240: (1.95, 0.60), 480: (0.0, 0.20)},
}
#: the gate's smoothing width at H₀ (work px)
_GATE_EPS_PX = 0.25


def gate_px(method: str | None, mouth_px: float | None) -> tuple[float, float]:
    """(H₀, S) of :func:`slit_gate` for ``method`` (``"lips"``, else the threshold's) on a mouth
    ``mouth_px`` wide: :data:`SLIT_GATE_PX` interpolated linearly in the size, held beyond its ends."""
    table = SLIT_GATE_PX["lips" if method == "lips" else "threshold"]
    sizes = sorted(table)
    px = float(mouth_px) if mouth_px is not None and np.isfinite(mouth_px) and mouth_px > 0 else float(sizes[0])
    return tuple(float(np.interp(px, sizes, [table[z][i] for z in sizes])) for i in range(2))


def slit_gate(h_px, h0, s):
    """The share of a thin opening's width the analysis sees, by its height ``h_px`` (work px, after the
    insets): g = 1 − exp(−softplus_ε(h − H₀)/S), ≈ 0 below H₀ (the median blur erases a slit that
    thin) and → 1 over a few S above it (the thin ends of a closing lens are lost first); softplus_ε
    (ε = 0.25 px) keeps it smooth at H₀."""
    u = _GATE_EPS_PX * jax.nn.softplus((jnp.asarray(h_px) - h0) / _GATE_EPS_PX)
    return 1.0 - jnp.exp(-u / s)


def measured(curves: Array, work_width: float, insets=None, gate=None) -> Array:
    """The measurement model: soft curves (3, F) (area, width, height) → what the analysis would
    measure at ``work_width`` px, ``insets`` (3,) work pixels (default :data:`MEASUREMENT_INSET_PX`;
    see the module docstring and :func:`inset_px`); ``gate`` (H₀, S) work px: the width and area of an
    opening also scaled by :func:`slit_gate` of its measured height (:func:`gate_px`; None: no gate)."""
    area, width, height = curves
    px = 1.0 / work_width
    d = inset_px(None, None) if insets is None else insets

    def shrink(x, d):
        return x - d * (1.0 - jnp.exp(-x / d))

    out = jnp.stack([
        shrink(area, d[0] * px * jnp.maximum(width, 1e-3)),
        shrink(width, d[1] * px),
        shrink(height, d[2] * px),
    ])
    if gate is None:
        return out
    g = slit_gate(out[2] * work_width, gate[0], gate[1])
    return out.at[:2].multiply(g)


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
