"""Is the mouth still in the box? A per-frame check on the box's mean colour.

A frame whose box shows no mouth (a black frame, a title card, the speaker gone) can still hold
dark pixels -- the outline of a cartoon letter -- that the threshold would call openings. Such
frames are reported with no opening and ``visible = False``.

Rule. The box's mean colour is converted to Y, Cr, Cb (rec 601, 0-255). The *reference* is the
median over the frames where the mouth is known to be there (the rest frames of ``--box auto``;
with a given box, the calibration window's frames whose mean colour is skin-like, ``133 <= Cr <=
185, 70 <= Cb <= 130, Y >= 40``, or all of them if fewer than a third are). A frame is visible when

* ``|Y - Y_ref| <= BRIGHTNESS_TOL * Y_ref``, and
* for colour video only (reference chroma more than 6 from grey), the chroma distance
  ``hypot(Cr - Cr_ref, Cb - Cb_ref) <= CHROMA_TOL``.

Measured (hand-placed boxes, the plain mean of the box): over each GRID clip the box's mean chroma
stays within 6.6 of its median (1.4-6.6 per clip, openings and teeth included), over the py-feat
face frames within 1.7 (smiles included), while the nearest py-feat title-card frame is 11.5 away
and black frames are at Y ~ 0. With the auto box's rest frames as reference no frame of any GRID
clip, of the TaL close-up or of the py-feat face portions is rejected. Greyscale video (the TaL
close-up) is judged on brightness only.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Reference", "box_colour", "reference_colour", "is_visible"]

BRIGHTNESS_TOL = 0.5
CHROMA_TOL = 8.0
GREY_CHROMA = 6.0
#: Pixels darker than this grey level are the mouth's cavity, not its colour (:func:`box_colour`).
DARK_Y = 40
#: The share of a crop's pixels that must be brighter than :data:`DARK_Y` for the cavity to be left out.
MIN_LIT = 0.25


@dataclass(frozen=True)
class Reference:
    """Mean (Y, Cr, Cb) of the box with the mouth in it, and whether the video has colour."""

    y: float
    cr: float
    cb: float
    colour: bool

    def as_list(self) -> list[float]:
        return [round(self.y, 2), round(self.cr, 2), round(self.cb, 2)]


def box_colour(crop: np.ndarray) -> tuple[float, float, float]:
    """Mean (Y, Cr, Cb) of a BGR crop (h, w, 3) uint8 (of every ``h // 32``-th row of tall crops:
    the same mean to well under a grey level, for a fraction of the memory read), over its pixels
    brighter than :data:`DARK_Y`: the mouth's dark cavity is left out, so that a wide opening in a
    tight box does not move the colour away from the mouth's (a simulated mouth open to 0.98 of its
    width in its natural box moved 9 in chroma, beyond :data:`CHROMA_TOL`, and was reported as
    gone). A crop with fewer than :data:`MIN_LIT` of its pixels that bright (a black frame) keeps
    its plain mean, which the brightness test rejects."""
    step = crop.shape[0] // 32
    view = np.ascontiguousarray(crop[::step] if step > 1 else crop)
    grey = cv2.cvtColor(view, cv2.COLOR_BGR2GRAY) if view.ndim == 3 and view.shape[2] == 3 else view
    lit = (grey >= DARK_Y).astype(np.uint8)
    enough = cv2.countNonZero(lit) >= MIN_LIT * lit.size
    b, g, r, _ = cv2.mean(view, mask=lit) if enough else cv2.mean(view)
    y = 0.299 * r + 0.587 * g + 0.114 * b
    return y, (r - y) * 0.713 + 128.0, (b - y) * 0.564 + 128.0


def _skin_like(c: np.ndarray) -> np.ndarray:
    return (c[:, 1] >= 133) & (c[:, 1] <= 185) & (c[:, 2] >= 70) & (c[:, 2] <= 130) & (c[:, 0] >= 40)


def reference_colour(colours: np.ndarray, *, known: bool = False) -> Reference:
    """Reference from frames' mean colours (n, 3); ``known``: the mouth is in all of them."""
    c = np.asarray(colours, dtype=float).reshape(-1, 3)
    if not known:
        skin = _skin_like(c)
        if skin.sum() * 3 >= len(c):
            c = c[skin]
    y, cr, cb = np.median(c, axis=0)
    colour = bool(np.hypot(cr - 128.0, cb - 128.0) > GREY_CHROMA)
    return Reference(float(y), float(cr), float(cb), colour)


def is_visible(ref: Reference, ycc: tuple[float, float, float]) -> bool:
    """True when a frame's mean box colour is close enough to the reference (module rule)."""
    y, cr, cb = ycc
    if abs(y - ref.y) > BRIGHTNESS_TOL * ref.y:
        return False
    if ref.colour and (cr - ref.cr) ** 2 + (cb - ref.cb) ** 2 > CHROMA_TOL**2:
        return False
    return True
