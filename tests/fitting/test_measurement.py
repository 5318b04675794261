"""The measurement model's insets and slit gate follow the analysis method and the mouth's size."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import Curves
from fitting import Target
import jax
import jax.numpy as jnp

from fitting.measurement import (LIPS_INSET_PX, MEASUREMENT_INSET_PX, SLIT_GATE_PX, gate_px, inset_px, measured,
                                 slit_gate)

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
    assert target.gate == gate_px("lips", 480.0) and target.window(0.0, 0.05).gate == target.gate
    soft = np.array([[0.1], [0.8], [0.2]])
    lips = np.asarray(measured(soft, 240.0, target.insets))
    thr = np.asarray(measured(soft, 240.0))
    # an opening loses its insets (≈ d for openings much larger than d), fewer pixels for the inner-lip
    # method at this size than for the threshold
    np.testing.assert_allclose(soft[1:] - lips[1:], np.array(target.insets[1:])[:, None] / 240.0, rtol=1e-3)
    assert np.all(lips >= thr) and np.all(lips < soft)


def test_gate_by_method_and_size():
    for method in ("threshold", "lips"):
        table = SLIT_GATE_PX[method]
        lo, hi = sorted(table)
        assert gate_px(method, lo) == pytest.approx(table[lo]) and gate_px(method, hi) == pytest.approx(table[hi])
        assert gate_px(method, 40) == gate_px(method, lo) and gate_px(method, 2000) == gate_px(method, hi)
        mid = gate_px(method, (lo + hi) / 2)
        assert mid == pytest.approx([(a + b) / 2 for a, b in zip(table[lo], table[hi])])
    assert gate_px(None, 240) == gate_px("threshold", 240)


def test_a_slit_thinner_than_the_gate_is_not_seen_and_a_tall_opening_is():
    h0, s = gate_px("threshold", 240)
    g = np.asarray(slit_gate(jnp.array([0.0, h0 - 1.0, h0, h0 + 3 * s, 20.0]), h0, s))
    assert g[0] < 1e-3 and g[1] < 0.02 and 0.1 < g[2] < 0.3 and 0.9 < g[3] < 0.97 and g[4] > 0.999
    assert np.all(np.diff(g) > 0)
    # a closing slit 1.5 work px high (after the insets) and 0.3 W wide: the threshold's analysis of a
    # 240 px mouth sees nothing there (benchmarks/calibrate_slit_gate.py); a 40 px opening keeps its width
    soft = np.array([[0.002, 0.05], [0.3, 0.7], [(1.5 + 0.95) / 240, 40 / 240]])
    with_gate = np.asarray(measured(soft, 240.0, None, (h0, s)))
    without = np.asarray(measured(soft, 240.0))
    assert with_gate[1, 0] < 0.1 * without[1, 0] and with_gate[0, 0] < 0.1 * without[0, 0]
    np.testing.assert_allclose(with_gate[:, 1], without[:, 1], rtol=1e-6)
    np.testing.assert_array_equal(with_gate[2], without[2])  # the height is not gated


def test_the_gated_model_is_differentiable():
    gate = (2.25, 0.6)
    x = jnp.array([[0.004, 0.01], [0.4, 0.6], [3.1 / 240, 5.2 / 240]], jnp.float64)
    v = jnp.array([[0.001, -0.002], [0.05, 0.03], [0.3 / 240, -0.4 / 240]], jnp.float64)
    f = lambda c: measured(c, 240.0, None, gate)  # noqa: E731
    eps = 1e-6
    # away from the gate's threshold and at it (the softplus keeps it smooth there)
    for point in (x, x.at[2].set(jnp.full(2, (2.25 + 0.95) / 240))):
        _, tangent = jax.jvp(f, (point,), (v,))
        fd = (f(point + eps * v) - f(point - eps * v)) / (2 * eps)
        np.testing.assert_allclose(np.asarray(tangent), np.asarray(fd), rtol=1e-6, atol=1e-10)
