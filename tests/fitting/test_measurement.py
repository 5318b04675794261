"""The measurement model's insets follow the analysis method and the mouth's size."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import Curves
from fitting import Target
from fitting.measurement import LIPS_INSET_PX, MEASUREMENT_INSET_PX, inset_px, measured

METRICS = ("area", "width", "height")


def test_insets_by_method_and_size():
    threshold = tuple(MEASUREMENT_INSET_PX[m] for m in METRICS)
    assert inset_px("threshold", 480) == threshold
    assert inset_px(None, 480) == threshold  # a curves CSV does not say its method: today's model
    lo, hi = sorted(LIPS_INSET_PX)
    assert inset_px("lips", lo) == pytest.approx([LIPS_INSET_PX[lo][m] for m in METRICS])
    assert inset_px("lips", hi) == pytest.approx([LIPS_INSET_PX[hi][m] for m in METRICS])
    mid = inset_px("lips", (lo + hi) / 2)
    assert mid == pytest.approx([(LIPS_INSET_PX[lo][m] + LIPS_INSET_PX[hi][m]) / 2 for m in METRICS])
    assert inset_px("lips", 40) == inset_px("lips", lo) and inset_px("lips", 800) == inset_px("lips", hi)
    assert inset_px("lips", float("nan")) == inset_px("lips", lo)


def test_the_target_carries_its_insets_into_the_model():
    n = 5
    curves = Curves(frame=np.arange(n), t=np.arange(n) / 60.0, count=np.ones(n, int), area=np.full(n, 0.1),
                    width=np.full(n, 0.8), height=np.full(n, 0.2), total_area=np.full(n, 0.1),
                    mouth_width_px=480.0, info={"method": "lips", "work_width": 240})
    target = Target.from_curves(curves)
    assert target.insets == inset_px("lips", 480.0) and target.window(0.0, 0.05).insets == target.insets
    soft = np.array([[0.1], [0.8], [0.2]])
    lips = np.asarray(measured(soft, 240.0, target.insets))
    thr = np.asarray(measured(soft, 240.0))
    # an opening loses its insets (≈ d for openings much larger than d), fewer pixels for the inner-lip
    # method at this size than for the threshold
    np.testing.assert_allclose(soft[1:] - lips[1:], np.array(target.insets[1:])[:, None] / 240.0, rtol=1e-3)
    assert np.all(lips >= thr) and np.all(lips < soft)
