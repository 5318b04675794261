"""``--box auto``: find the mouth corners without a hand-drawn box, offline.

Two ways to find the mouth, both ending in the same *mouth-line* detector:

* **Whole face** (``method="face"``, :mod:`.face`): OpenCV's frontal-face Haar cascade (shipped with
  opencv-contrib) finds the face; the mouth is searched in its lower part (rows 0.6-1.0 of the
  face box, columns 0.15-0.85), with a prior on the row (0.8 of the face height).
* **Close-up** (``method="lips"``, :mod:`.closeup`): when no frontal face is found anywhere in the scanned frames
  (the paper's set-up, the TaL lip camera, rendered mouths) the whole frame is searched.

Modules: :mod:`.face` and :mod:`.closeup` (one per route), :mod:`.mouth_line` (the detector both
end in), :mod:`.common` (the data types and the rest-frame choice), :mod:`.dispatch`
(:func:`auto_box`: which frames, which route when).
"""

from .common import AutoBox as AutoBox
from .common import MouthLine as MouthLine
from .dispatch import SAMPLES as SAMPLES
from .dispatch import SCAN_FRAMES as SCAN_FRAMES
from .dispatch import SCAN_MAX_S as SCAN_MAX_S
from .dispatch import SCAN_S as SCAN_S
from .dispatch import auto_box as auto_box
from .dispatch import find_mouth_box as find_mouth_box
from .dispatch import sample_frames as sample_frames
from .face import find_face as find_face
from .mouth_line import find_mouth_line as find_mouth_line

__all__ = ["AutoBox", "MouthLine", "find_mouth_line", "find_face", "find_mouth_box", "auto_box", "sample_frames"]
