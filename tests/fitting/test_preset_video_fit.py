"""Issue #14: videos rendered by ``jaxlips simulate single`` (the preset: 0.25 s ramp, hard breaking
switch, values away from the defaults) are fitted by ``jaxlips fit`` with its default options.

What makes this work (fitting.orchestrate.fit_clip on a video): the fit breaks the saliva by the hard
switch with its break instants' derivatives (:func:`jaxlips.lips.saliva.event_damage_update`), fits the
ramp's duration ``rise`` as a nuisance from the presets' 0.25 s, and its window runs to the end of an
opening that does not close (``fitting.window.MAX_DURATION``), where the corner columns break late as
the evaporation lowers their threshold, LM refines through curves smoothed over 1 and 0.5 frames
(``fitting.orchestrate.REFINE_BLURS``) and polishes the end (``fit(polish=True)``), and the measurement model takes the inner-lip method's own
insets (``fitting.measurement.LIPS_INSET_PX``). Measured before these (0.1, 60): glue +31 %,
evaporation 231 /s (5.7 SE off); with all but the last, (0.06, 120) came back +20 % / +34 %.

One pair, rendered and fitted by the command line's own entry point
(``jaxlips.cli.main(["simulate", …])`` then ``main(["fit", …])``, exactly the arguments a user
types), in one process of its own: float32 as a user runs it (under this suite's 64-bit mode LM's
arithmetic differs: the rugged loss of a (0.1, 60) clip ended at -8.7 % in the evaporation rate where
the command ends at -2.5 %). One pair is what the issue's must-hold asks of this chain (a video of
``jaxlips simulate single`` with values of our choice); its "at least two pairs rendered, extracted
and fitted" are the whole-chain recovery test's (``test_fitting_recovery.py``: the issue's "render
and fit the same way"). Until session 25 this test fitted a second pair, (0.14, 40): +2.5 / +1.6 %,
z +0.2 / +0.0, for 85 s of the suite's CPU, which then ran 9 min 50 s from a clean clone against the
10 minutes allowed. ``benchmarks/preset_recovery.py`` fits twelve pairs, with the figures in its
docstring.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

#: (glue strength, evaporation rate /s): away from the defaults (0.08, 0 /s), stronger glue drying
#: fast. Measured (``benchmarks/preset_recovery.py``, the same commands, one XLA thread as here; session
#: 24, after the lips method's b0d089d): 0.1214 ± 0.0035 (+1.1 %, z +0.4), 91.5 ± 4.1 /s (+1.7 %, z +0.4);
#: session 23: +3.3 / +4.3 %. (The pair dropped in session 25, (0.14, 40), has an evaporation error bar of
#: ±15 /s, 37 %: a weaker check of the 2.5 SE bound than this pair's 4.5 %.)
PAIRS = ((0.12, 90.0),)


def test_a_single_preset_video_is_fitted_with_the_default_options(tmp_path):
    script = textwrap.dedent(f"""
        import sys
        from jaxlips.cli import main
        for g, phi in {PAIRS!r}:
            d = f"{tmp_path}/{{g:g}}_{{phi:g}}"
            for argv in (["simulate", "single", "--resolution", "coarse", "--glue-strength", str(g),
                          "--evaporation-rate", str(phi), "--video", d + "/v.mp4", "--out", d + "/sim"],
                         ["fit", d + "/v.mp4", "--box", "auto", "--scenario", "single", "--no-nonsticky",
                          "--out", d + "/fit"]):
                rc = main(argv)
                if rc:
                    sys.exit(f"{{argv[:2]}} ({{g:g}}, {{phi:g}}): exit {{rc}}")
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=1500)
    assert done.returncode == 0, done.stderr[-3000:]
    failures = []
    for g, phi in PAIRS:
        got = json.loads((tmp_path / f"{g:g}_{phi:g}" / "fit" / "params.json").read_text())
        assert got["converged"], got["message"]
        assert set(got["parameters"]) >= {"glue_strength", "evaporation_rate", "onset", "muscle_gain", "rise"}
        assert got["window"][1] >= 0.9  # the opening, to the end of the clip
        assert "systematic error" in got["stderr_method"]  # the error bars carry the measurement's term
        # its renders measured on the video's frames, each camera at its phase (these were one frame
        # short and 0.02 frame off when the render's grid followed the simulation's origin, whole ms)
        sf = got["systematic_frames"]
        assert [r["frames"] for r in sf["renders"]] == [sf["fit"]] * 3
        assert [r["measured_phase"] for r in sf["renders"]] == pytest.approx([r["phase"] for r in sf["renders"]], abs=1e-3)
        assert 0.15 < got["rise"] < 0.4  # the preset's 0.25 s
        for name, true in (("glue_strength", g), ("evaporation_rate", phi)):
            rel = got[name] / true - 1
            z = (got[name] - true) / got[f"{name}_stderr"]
            print(f"({g:g}, {phi:g}) {name}: {got[name]:.5g} ± {got[f'{name}_stderr']:.2g} ({100 * rel:+.1f} %), "
                  f"true {true:g}, z = {z:+.2f}")
            if not (abs(rel) <= 0.05 and abs(z) <= 2.5):
                failures.append(((g, phi), name, rel, z))
    assert not failures, failures
