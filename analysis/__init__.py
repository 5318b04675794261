"""Video analysis: the reference paper's mouth-opening metrics from any video.

Leach & Maddock, *An Evaluation Approach for a Physically-Based Sticky Lip Model* (Computers
2019), section 2: per frame, the number of mouth openings and the largest opening's area, width
and height, normalised by the natural mouth width; over time their frame-to-frame differences and
L2 distances between curves; openings tracked across frames with merge/split events.

Public API (everything else is internal)::

    extract(source, *, box="auto", threshold="auto", teeth=False, hull=False,
            work_width=200, min_area=5e-4, fps=None, channel_order="bgr",
            check_mouth=True, progress=None, on_frame=None) -> Curves
        source: video path, or an iterable of (H, W[, 3]) images / (t, image) pairs / Frames
        (BGR unless channel_order="rgb"; bare images get t = index / fps, fps default 60).
    Curves: arrays frame, t (s), count, area, width, height, total_area (n_frames,), all
        normalised by the mouth width W = box width (area by W**2), largest opening, 0 if none;
        visible (bool: the mouth check passed); d_width, d_area (frame differences);
        openings[i] (k, 7: OPENING_COLUMNS) and ids[i] (k,) per frame; events (merge/split);
        box (Box used); mouth_width_px; info (threshold and its rule, auto box, kernel, ...).
    write_csv(curves, path), read_csv(path) -> Curves   (read_csv names missing columns)
    write_json(curves, path), read_json(path) -> Curves
    l2_distance(t_a, y_a, t_b, y_b, *, continuous=False) -> float   (resamples if times differ)
    resample(t, y, t_new), frame_difference(y), time_derivative(t, y)
    Box(x, y, w, h), parse_box(text), auto_box(source) -> AutoBox(box, method, frames, ...)
    iter_frames(source, *, fps=None, channel_order="bgr") -> Iterator[Frame(index, t, image)]
    plot_curves(curves, path), ContactSheet (pass as on_frame, then .write(path))
    AnalysisError: bad input, with a one-line message.

Example::

    from analysis import extract, l2_distance
    real = extract("real.mp4", box=(412, 300, 800, 500))
    sim = extract(rendered_frames, fps=60, channel_order="rgb")      # box found automatically
    d = l2_distance(real.t, real.area, sim.t, sim.area)
"""

from .autobox import AutoBox as AutoBox
from .autobox import auto_box as auto_box
from .curves import CSV_COLUMNS as CSV_COLUMNS
from .curves import REQUIRED_COLUMNS as REQUIRED_COLUMNS
from .curves import Curves as Curves
from .curves import read_csv as read_csv
from .curves import read_json as read_json
from .curves import write_csv as write_csv
from .curves import write_json as write_json
from .errors import AnalysisError as AnalysisError
from .metrics import OPENING_COLUMNS as OPENING_COLUMNS
from .metrics import frame_difference as frame_difference
from .metrics import l2_distance as l2_distance
from .metrics import resample as resample
from .metrics import time_derivative as time_derivative
from .pipeline import FrameResult as FrameResult
from .pipeline import extract as extract
from .plots import ContactSheet as ContactSheet
from .plots import plot_curves as plot_curves
from .roi import Box as Box
from .roi import parse_box as parse_box
from .segment import CANONICAL_WIDTH as CANONICAL_WIDTH
from .tracking import Event as Event
from .video import Frame as Frame
from .video import iter_frames as iter_frames
