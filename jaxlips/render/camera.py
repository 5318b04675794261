"""The camera: orthographic and frontal, looking along −z (the mesh's x to the right, y up).

A pixel (column c, row r) of a :class:`Camera` covers x ∈ x0 + [c, c+1)·s, y ∈ y0 − [r, r+1)·s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jaxlips.lips.mesh import LipMesh

__all__ = ["Camera", "natural_box"]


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


