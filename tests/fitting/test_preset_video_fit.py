"""Issue #14: a video rendered by ``jaxlips simulate single`` (the preset: 0.25 s ramp, hard breaking
switch, values away from the defaults) is fitted by ``jaxlips fit`` with its default options.

What makes this work (fitting.orchestrate.fit_clip on a video): the fit breaks the saliva by the hard
switch with its break instants' derivatives (:func:`jaxlips.lips.saliva.event_damage_update`), fits the
ramp's duration ``rise`` as a nuisance from the presets' 0.25 s, and its window runs to the end of an
opening that does not close (``fitting.window.MAX_DURATION``), where the corner columns break late as
the evaporation lowers their threshold, LM refines through curves smoothed over 1 and 0.5 frames
(``fitting.orchestrate.REFINE_BLURS``) and polishes the end (``fit(polish=True)``), and the measurement model takes the inner-lip method's own
insets (``fitting.measurement.LIPS_INSET_PX``). Measured before these (0.1, 60): glue +31 %,
evaporation 231 /s (5.7 SE off); with all but the last, (0.06, 120) came back +20 % / +34 %.

Both commands run as a user runs them (subprocesses: float32, no 64-bit mode; under this suite's
64-bit mode LM's arithmetic differs and the rugged loss of a (0.1, 60) clip ended at -8.7 % in the
evaporation rate where the command ends at -2.5 %). One pair here, the cheapest of those that
pass (~90 s on 2 cores, against ~190 s for (0.06, 120 /s), which passes too); a second one, (0.14,
40 /s), passed here as well, but the two took ~250 s of the suite, which then ran past 10 minutes
(678 s); ``benchmarks/preset_recovery.py`` fits twelve, with the figures in its docstring.
"""

from __future__ import annotations

import json
import subprocess
import sys


def _jaxlips(*args: str) -> None:
    done = subprocess.run([sys.executable, "-m", "jaxlips.cli", *args], capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]


def test_a_single_preset_video_is_fitted_with_the_default_options(tmp_path):
    """Glue stronger than the default, drying (the defaults are 0.08, 0 /s). Measured
    (``benchmarks/preset_recovery.py``, the same commands): 0.1220 ± 0.0042 (+1.7 %, z +0.5),
    88.6 ± 3.4 /s (−1.6 %, z −0.4)."""
    truth = {"glue_strength": 0.12, "evaporation_rate": 90.0}
    video = tmp_path / "v.mp4"
    _jaxlips("simulate", "single", "--resolution", "coarse", "--glue-strength", str(truth["glue_strength"]),
             "--evaporation-rate", str(truth["evaporation_rate"]), "--video", str(video), "--out", str(tmp_path / "sim"))
    _jaxlips("fit", str(video), "--box", "auto", "--scenario", "single", "--no-nonsticky", "--out", str(tmp_path / "fit"))
    got = json.loads((tmp_path / "fit" / "params.json").read_text())
    assert got["converged"], got["message"]
    assert set(got["parameters"]) >= {"glue_strength", "evaporation_rate", "onset", "muscle_gain", "rise"}
    assert got["window"][1] >= 0.9  # the opening, to the end of the clip
    assert "systematic error" in got["stderr_method"]  # the error bars carry the measurement's term
    assert 0.15 < got["rise"] < 0.4  # the preset's 0.25 s
    for name, true in truth.items():
        rel = got[name] / true - 1
        z = (got[name] - true) / got[f"{name}_stderr"]
        print(f"{name}: {got[name]:.5g} ± {got[f'{name}_stderr']:.2g} ({100 * rel:+.1f} %), true {true:g}, z = {z:+.2f}")
        assert abs(rel) <= 0.05 and abs(z) <= 2.5, (name, rel, z)
