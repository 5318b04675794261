"""The real clips of ``shared/data/real``: speech vs silence, rest vs open, frames without a face."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import extract

ALIGNED = ["bbaf2n", "bbbm2p", "pbbp4p", "pbib8p", "sbbbzp", "swwp2s"]
SPEAKER = {"swwp2s": "s2"}
#: clips whose speaker holds the lips apart before speaking (swwp2s: FaceMesh's inner-lip area is
#: 140-220 px² over frames 0-11 of the leading silence, as large as during speech)
OPEN_BEFORE_SPEECH = {"swwp2s"}


def read_align(path):
    """(start_frame, end_frame, word) rows; GRID stores 1/1000 frame units at 25 fps."""
    rows = []
    for line in path.read_text().split("\n"):
        if line.strip():
            s, e, w = line.split()
            rows.append((int(s) / 1000, int(e) / 1000, w))
    return rows


@pytest.mark.parametrize("name", ALIGNED)
def test_grid_speech_opens_more_than_silence(shared, name):
    align = read_align(shared("data", "real", "grid", "align", f"{SPEAKER.get(name, 's1')}_{name}.align"))
    assert align[0][2] == "sil" and align[-1][2] == "sil"
    c = extract(shared("data", "real", "grid", f"{name}.mpg"))
    f = c.frame
    speech = (f >= align[0][1]) & (f < align[-1][0])
    # leading and trailing silence, leaving 3 frames (120 ms) for the lips to move before and
    # after the sound
    sil = (f < align[0][1] - 3) | (f >= align[-1][0] + 3)
    if name in OPEN_BEFORE_SPEECH:  # the lips are apart in the leading silence: trailing only
        sil = f >= align[-1][0] + 3
    assert sil.sum() >= 10 and speech.sum() >= 20
    a_speech, a_sil = c.area[speech].mean(), c.area[sil].mean()
    assert a_speech > 1.5 * a_sil, (a_speech, a_sil)
    assert a_speech > 1e-3  # openings are really found during speech (0.1 % of W^2)
    assert (c.count[speech] > 0).mean() > 0.25  # GRID sentences are full of b/p/m closures


def test_lip_closeup_rest_and_open_frames(shared):
    c = extract(shared("data", "real", "tal", "tal80_70ms_003_cal_lips.mp4"))
    assert len(c) == 298 and c.t[1] == pytest.approx(1 / 60, abs=1e-6)
    # chosen by eye: lips together (rest) / a dark cavity between the lips (open); frames 10-12
    # and 129-133 are the lips parting (the lower lip drops, the teeth show), not rest
    rest = list(range(0, 10)) + list(range(126, 129)) + list(range(272, 298))
    open_ = [20, 32, 64, 112, 192, 208]
    assert (c.count[rest] == 0).all(), c.count[rest]
    assert (c.count[open_] >= 1).all(), c.count[open_]
    assert c.area[open_].min() > 5e-4
    assert c.info["auto_box"]["method"] == "lips"


@pytest.mark.parametrize(
    "name,no_face",
    [("face_noface.mov", slice(80, None)), ("noface_face.mov", slice(0, 88))],
)
def test_frames_without_a_face_have_no_opening(shared, name, no_face):
    c = extract(shared("data", "real", "pyfeat", name))
    assert len(c) == 169
    assert (c.count[no_face] == 0).all()
    assert not c.visible[no_face].any()
    face = slice(None, 70) if name.startswith("face_") else slice(100, 165)
    assert c.visible[face].all()
    # variable frame rate: the times are the container's, not index / fps
    dt = np.diff(c.t)
    assert (dt > 0).all() and dt.max() - dt.min() > 0.005


def test_smile_clip_runs(shared):
    c = extract(shared("data", "real", "pyfeat", "single_face.mp4"), teeth=True, hull=True)
    assert len(c) == 72 and c.visible.all()
    assert c.info["auto_box"]["method"] == "face"
