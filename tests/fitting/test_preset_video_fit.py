"""Issue #14: a video rendered by ``jaxlips simulate single`` (the preset: 0.25 s ramp, hard breaking
switch, values away from the defaults) is fitted by ``jaxlips fit`` with its default options.

What makes this work (fitting.orchestrate.fit_clip on a video): the fit breaks the saliva by the hard
switch with its break instants' derivatives (:func:`jaxlips.lips.saliva.event_damage_update`), fits the
ramp's duration ``rise`` as a nuisance from the presets' 0.25 s, and its window runs to the end of an
opening that does not close (``fitting.window.MAX_DURATION``), where the corner columns break late as
the evaporation lowers their threshold, LM refines through curves smoothed over 1 and 0.5 frames
(``fitting.orchestrate.REFINE_BLURS``), and the measurement model takes the inner-lip method's own
insets (``fitting.measurement.LIPS_INSET_PX``). Measured before these (0.1, 60): glue +31 %,
evaporation 231 /s (5.7 SE off); with all but the last, (0.06, 120) came back +20 % / +34 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from fitting import fit_clip
from jaxlips.cli import main

#: (glue strength, evaporation rate /s): a strong glue drying slowly, whose corners break late one by
#: one, and a weak glue drying fast, open across the mouth within 10 frames (the defaults: 0.08, 0)
PAIRS = ((0.1, 60.0), (0.06, 120.0))


@pytest.mark.parametrize("glue, evaporation", PAIRS)
def test_a_single_preset_video_is_fitted_with_the_default_options(tmp_path, glue, evaporation):
    truth = {"glue_strength": glue, "evaporation_rate": evaporation}
    video = tmp_path / "v.mp4"
    rc = main(["simulate", "single", "--resolution", "coarse", "--glue-strength", str(glue),
               "--evaporation-rate", str(evaporation), "--video", str(video), "--out", str(tmp_path / "sim")])
    assert rc == 0 and video.exists()
    result = fit_clip(video, None, nonsticky=False, progress=False)  # the defaults of jaxlips fit v.mp4
    assert result.converged, result.summary()
    assert set(result.names) >= {"glue_strength", "evaporation_rate", "onset", "muscle_gain", "rise"}
    assert result.extra["window"][1] >= 0.9  # the opening to the end of the clip
    for name, true in truth.items():
        rel = result.values[name] / true - 1
        z = (result.values[name] - true) / result.stderr[name]
        print(f"{name}: {result.values[name]:.5g} ± {result.stderr[name]:.2g} ({100 * rel:+.1f} %), true {true:g}, "
              f"z = {z:+.2f}")
        assert abs(z) <= 2.5, (name, z, result.summary())
        # measured (jaxlips fit's output): (0.1, 60) -> 0.1023 ± 0.0041, 58.5 ± 2.3 (+2.3 %, -2.5 %);
        # (0.06, 120) -> 0.0617 ± 0.0054, 120.4 ± 2.9 (+2.9 %, +0.4 %)
        assert abs(rel) <= 0.05, (name, rel, result.summary())
    assert "+render" in result.stderr_method  # the error bars carry the measurement's systematic term
    assert np.isfinite(result.values["rise"]) and 0.15 < result.values["rise"] < 0.4  # the preset's 0.25 s
