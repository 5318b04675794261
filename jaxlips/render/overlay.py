"""A contact sheet of hard-rendered frames with the soft opening mask's 0.5 contour drawn on them:
to see at a glance that what the fit differentiates is the opening a camera shows."""

from __future__ import annotations

import os

import numpy as np

from jaxlips.io.atomic import atomic_open
from jaxlips.render.outline import MouthOutline
from jaxlips.render.painter import render_frame
from jaxlips.render.raster import raster_mask

__all__ = ["overlay_sheet"]


def overlay_sheet(mesh, camera, positions, damage, time, path, *, tiles: int = 8, tile_width: int = 320):
    """Contact sheet (PNG/JPG, written atomically) of ``tiles`` rendered frames spread over the run,
    each with the soft mask's 0.5 contour drawn in green and its frame index and time."""
    import cv2
    import jax
    import jax.numpy as jnp

    outline = MouthOutline.of(mesh)
    pix = jnp.asarray(camera.pixel_centres().reshape(-1, 2))
    mask_fn = jax.jit(lambda x, d: raster_mask(outline, x, d, pix, camera.pixel))
    pick = np.unique(np.linspace(0, len(positions) - 1, min(tiles, len(positions))).round().astype(int))
    imgs = []
    for f in pick:
        img = render_frame(mesh, positions[f], damage[f], camera)
        m = np.asarray(mask_fn(jnp.asarray(positions[f]), jnp.asarray(damage[f]))).reshape(camera.height, camera.width)
        contours, _ = cv2.findContours((m >= 0.5).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(img, contours, -1, (0, 230, 0), 1, cv2.LINE_AA)
        s = tile_width / img.shape[1]
        img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
        cv2.rectangle(img, (0, 0), (img.shape[1], 16), (0, 0, 0), -1)
        label = f"#{f} t={time[f]:.3f}s mask contours={len(contours)}"
        cv2.putText(img, label, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        imgs.append(img)
    cols = min(4, len(imgs))
    rows = -(-len(imgs) // cols)
    h, w = imgs[0].shape[:2]
    sheet = np.full((rows * (h + 4), cols * (w + 4), 3), 40, np.uint8)
    for i, img in enumerate(imgs):
        r, c = divmod(i, cols)
        sheet[r * (h + 4) + 2 : r * (h + 4) + 2 + h, c * (w + 4) + 2 : c * (w + 4) + 2 + w] = img
    ext = os.path.splitext(str(path))[1].lower() or ".png"
    if ext not in (".png", ".jpg", ".jpeg"):
        raise ValueError(f"{path}: the overlay sheet must be .png or .jpg")
    ok, data = cv2.imencode(ext, sheet)
    if not ok:
        raise ValueError(f"could not encode the overlay sheet as {ext}")
    with atomic_open(path, "wb") as fh:
        fh.write(data.tobytes())
    return len(imgs)
