"""Rendering the simulated mouth: hard (what a camera sees) and soft (what the fitter differentiates).

Modules: :mod:`~jaxlips.render.camera` (the frontal orthographic camera), :mod:`~jaxlips.render.painter`
(the hard render, NumPy + OpenCV), :mod:`~jaxlips.render.outline` (the mouth outline the soft
metrics read), :mod:`~jaxlips.render.profile` (the differentiable gap-profile metrics the fit uses),
:mod:`~jaxlips.render.raster` (a differentiable soft silhouette on a pixel grid) and
:mod:`~jaxlips.render.overlay` (a contact sheet of renders with the soft mask's contour). Video
files: :func:`jaxlips.io.write_video`.

Every metric is normalised by the natural mouth width W (corner to corner at rest): area by W².
"""

from jaxlips.lazy_exports import lazy_exports

_LAZY = {
    "Camera": "camera",
    "natural_box": "camera",
    "render_frame": "painter",
    "render_frames": "painter",
    "MouthOutline": "outline",
    "PROFILE_METRICS": "profile",
    "profile_metrics": "profile",
    "RASTER_METRICS": "raster",
    "raster_mask": "raster",
    "raster_metrics": "raster",
    "overlay_sheet": "overlay",
}

__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
