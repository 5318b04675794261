"""Lips that close and stick again: contact, re-forming saliva, an activation over time.

Coarse mesh; two open/close cycles of the muscles (0.8 s): the activation rises 0 → 1 over 0.15 s from
0.05 s, falls back by 0.32 s, rests 0.1 s, and repeats from 0.42 s. Behaviour with the hard switch in
float32 (as the CLI runs), gradients in float64 with the smooth damage.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlips import mouth_mesh, simulate
from jaxlips.lips.activation import ActivationCurve, bspline_basis, read_activation_csv, second_differences
from jaxlips.lips.constants import VISIBLE_GAP
from jaxlips.lips.contact import pair_opening
from jaxlips.lips.moisture import stickiness
from jaxlips.lips.saliva import break_threshold
from jaxlips.lips.scene import make_scene

TIMES = (0.0, 0.05, 0.2, 0.32, 0.42, 0.57, 0.69, 0.8)
LEVELS = (0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0)
PERIOD_FRAMES = 22  # the second cycle starts 0.37 s = 22.2 frames after the first
#: the largest closing (negative pair opening, m) allowed: 1/6 of the 0.3 mm film, 1/10 of the visible gap
CONTACT_TOLERANCE = 5e-5


@pytest.fixture(scope="module")
def coarse():
    return mouth_mesh("coarse")


def _two_cycles(coarse, *, evaporation_rate=0.0, hard=True, dtype=jnp.float32, **kw):
    act = ActivationCurve.table(TIMES, LEVELS, dtype=dtype)
    return make_scene(coarse, activation=act, hard=hard, glue_strength=0.08, evaporation_rate=evaporation_rate,
                      dtype=dtype, **kw)


@pytest.fixture(scope="module")
def runs(coarse):
    out = {}
    for phi in (0.0, 40.0):
        scene = _two_cycles(coarse, evaporation_rate=phi)
        out[phi] = (scene, simulate(scene, TIMES[-1]))
    return out


def _open_columns(traj):
    return (np.asarray(traj.gap) > VISIBLE_GAP).sum(1)


def test_the_mouth_opens_closes_and_opens_again(runs):
    scene, traj = runs[0.0]
    cols = _open_columns(traj)
    opened = np.flatnonzero(cols > 0)
    assert len(opened), cols
    cycles = np.split(opened, np.flatnonzero(np.diff(opened) > 1) + 1)
    assert len(cycles) == 2, cols  # two openings with a closure between
    closed = np.arange(cycles[0][-1] + 1, cycles[1][0])
    assert len(closed) >= 5 and np.all(cols[closed] == 0)


def test_broken_saliva_reforms_after_a_closure_and_the_second_opening_zips_from_the_centre(runs):
    scene, traj = runs[0.0]
    d = np.asarray(traj.damage)
    cols = _open_columns(traj)
    first = int(np.argmax(cols > 0))
    assert d[first + 5].max() > 0.99  # broken in the first opening
    closed = np.flatnonzero((cols == 0) & (np.arange(len(cols)) > first))[8]  # well into the closure
    assert d[closed].max() < 0.05, d[closed]  # re-formed
    # the second opening: the first elements to break again are the central ones
    again = closed + int(np.argmax((d[closed:] > 0.5).any(1)))
    x = np.abs(np.asarray(scene.saliva_position))
    first_broken = np.flatnonzero(d[again] > 0.5)
    assert x[first_broken].max() <= np.unique(np.round(x, 6))[1] + 1e-6, (x[first_broken], np.unique(x))
    assert (d[-12] > 0.5).sum() > len(first_broken)  # and zips outward
    # with no re-forming (heal_time = inf) the saliva stays broken and the second opening is at once wide
    scene_inf = eqx.tree_at(lambda s: s.contact.heal_time, scene, jnp.asarray(jnp.inf, scene.dtype))
    d_inf = np.asarray(simulate(scene_inf, TIMES[-1]).damage)
    assert d_inf[closed].max() > 0.99


def test_closing_lips_do_not_pass_into_each_other(coarse, runs):
    """The opening of every slit pair of the mouth line (0 at rest) stays >= −CONTACT_TOLERANCE; without
    the contact (fraction 0, re-forming off so the film stays broken) closing lips cross to −0.2 mm."""
    for phi, (scene, traj) in runs.items():
        pairs = np.unique(np.asarray(scene.contact.saliva_pairs))
        opening = np.asarray(jax.vmap(lambda u: pair_opening(scene.contact, u.T))(traj.u))[:, pairs]
        assert opening.min() >= -CONTACT_TOLERANCE, (phi, opening.min())
        assert np.asarray(traj.gap).min() >= -CONTACT_TOLERANCE
    scene, _ = runs[0.0]
    off = eqx.tree_at(lambda s: (s.contact.fraction, s.contact.heal_time), scene,
                      (jnp.asarray(0.0, scene.dtype), jnp.asarray(jnp.inf, scene.dtype)))
    on = eqx.tree_at(lambda s: s.contact.heal_time, scene, jnp.asarray(jnp.inf, scene.dtype))
    pairs = np.unique(np.asarray(scene.contact.saliva_pairs))
    mins = []
    for s in (off, on):
        u = simulate(s, TIMES[-1]).u
        mins.append(float(np.asarray(jax.vmap(lambda v: pair_opening(s.contact, v.T))(u))[:, pairs].min()))
    assert mins[0] < -3 * CONTACT_TOLERANCE and mins[1] >= -CONTACT_TOLERANCE, mins


def _break_frames(traj):
    """(first, again): for each saliva element broken in the first opening, the frame it breaks
    (damage > 0.5) and the frame it breaks again after it has re-formed (damage < 0.05)."""
    d = np.asarray(traj.damage)
    frames = np.arange(len(d))[:, None]
    first = np.argmax(d > 0.5, axis=0)
    broke = (d > 0.5).any(0) & (d[0] < 0.5)
    healed = np.argmax((frames > first) & (d < 0.05), axis=0)
    again = np.argmax((frames > healed) & (d > 0.5), axis=0)
    keep = broke & (first < PERIOD_FRAMES) & (healed > 0) & (again > 0)
    return first[keep], again[keep]


def test_a_reformed_bond_breaks_at_the_moisture_of_its_time(runs):
    """Without evaporation both cycles break alike; drying (φ = 40 /s) lowers the re-formed bonds'
    threshold to that of their time, 1 + (λ_max − 1) g s(M₀ − φt), so the second opening runs ahead."""
    first0, again0 = _break_frames(runs[0.0][1])
    # each element breaks again one period (0.37 s = 22.2 frames) after its first break, within a frame
    assert len(first0) >= 8 and np.all(np.abs(again0 - first0 - 0.37 * 60) <= 1), again0 - first0
    first, again = _break_frames(runs[40.0][1])
    assert np.mean(again - first) < np.mean(again0 - first0) - 0.3, (again - first, again0 - first0)
    scene, traj = runs[40.0]
    cols = _open_columns(traj)
    k = int(np.argmax(cols > 0))
    assert cols[k + PERIOD_FRAMES] > cols[k], (cols[k], cols[k + PERIOD_FRAMES])
    t = np.asarray(traj.time)
    expect = break_threshold(0.08, stickiness(np.maximum(100.0 - 40.0 * t, 0.0), 100.0), float(scene.lambda_max))
    np.testing.assert_allclose(np.asarray(traj.threshold)[:, 0], np.asarray(expect), rtol=1e-6)
    assert traj.threshold[k + PERIOD_FRAMES, 0] < traj.threshold[k, 0]


def test_jvp_through_a_closure_and_reopening_matches_central_differences(coarse):
    """Gaps and damage at frames in the first opening, the closure and the second opening, w.r.t.
    glue strength, evaporation rate and the second peak's knot of the activation (smooth damage,
    float64). Measured relative errors at a step 1e-6 of the value: 4e-7, 1e-7, 5e-5."""
    base = _two_cycles(coarse, evaporation_rate=40.0, hard=False, dtype=jnp.float64)
    frames = np.array([8, 12, 20, 30, 34, 40])

    @jax.jit
    def measure(glue, phi, knot):
        s = base.with_parameters(glue_strength=glue, evaporation_rate=phi)
        s = eqx.tree_at(lambda s: s.muscles.curve.values, s, s.muscles.curve.values.at[5].set(knot))
        traj = simulate(s, n_frames=int(frames.max()) + 1)
        return jnp.concatenate([traj.gap[frames].sum(1), traj.damage[frames].sum(1)])

    p0 = (jnp.asarray(0.08), jnp.asarray(40.0), jnp.asarray(1.0))
    for k in range(3):
        tangent = tuple(jnp.asarray(1.0 if i == k else 0.0) for i in range(3))
        _, jv = jax.jvp(measure, p0, tangent)
        h = 1e-6 * float(p0[k])
        up = tuple(p + (h if i == k else 0.0) for i, p in enumerate(p0))
        dn = tuple(p - (h if i == k else 0.0) for i, p in enumerate(p0))
        fd = (np.asarray(measure(*up)) - np.asarray(measure(*dn))) / (2 * h)
        assert np.linalg.norm(fd) > 0
        rel = np.linalg.norm(np.asarray(jv) - fd) / np.linalg.norm(fd)
        assert rel <= 1e-4, (k, rel)


# ---------------------------------------------------------------- the activation curve


def test_activation_table_is_linear_between_rows_and_constant_beyond():
    act = ActivationCurve.table([0.1, 0.3, 0.5], [0.0, 1.0, 0.5], dtype=jnp.float64)
    np.testing.assert_allclose(np.asarray(act(jnp.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.9]))),
                               [0.0, 0.0, 0.5, 1.0, 0.75, 0.5, 0.5], atol=1e-12)


def test_activation_spline_sums_to_one_inside_and_is_positive():
    c = np.ones(8)
    act = ActivationCurve.spline(0.0, 0.1, c, dtype=jnp.float64)
    inside = jnp.linspace(0.1, 0.6, 51)
    np.testing.assert_allclose(np.asarray(act(inside)), 1.0, atol=1e-12)
    assert float(bspline_basis(0.0)) == pytest.approx(2 / 3)
    rng = np.random.default_rng(0)
    act = ActivationCurve.spline(0.0, 0.1, rng.uniform(0, 2, 8), dtype=jnp.float64)
    assert np.all(np.asarray(act(jnp.linspace(-0.5, 1.5, 401))) >= 0)
    np.testing.assert_allclose(np.asarray(second_differences(jnp.arange(6.0))), 0.0)


def test_a_muscle_curve_is_shifted_by_the_onset(coarse):
    act = ActivationCurve.table([0.0, 0.2], [0.0, 1.0], dtype=jnp.float64)
    scene = make_scene(coarse, activation=act, onset=0.1, dtype=jnp.float64)
    assert float(scene.muscles.activation(0.2)) == pytest.approx(0.5)


@pytest.mark.parametrize("times, values, message", [
    ((0.0, 0.1, 0.1), (0.0, 1.0, 0.0), "strictly increasing"),
    ((0.0, 0.1), (0.0, -1.0), ">= 0"),
    ((0.0, np.nan), (0.0, 1.0), "finite"),
    ((0.0, 0.1), (0.0,), "as many times as values"),
])
def test_bad_activations_are_refused_in_one_line(times, values, message):
    with pytest.raises(ValueError, match=message):
        ActivationCurve.table(times, values)


def test_activation_csv_rows(tmp_path):
    good = tmp_path / "act.csv"
    good.write_text("t,a\n0,0\n0.2,1\n0.4,0\n")
    t, a = read_activation_csv(good)
    np.testing.assert_array_equal(t, [0, 0.2, 0.4])
    np.testing.assert_array_equal(a, [0, 1, 0])
    bad = tmp_path / "bad.csv"
    bad.write_text("t,a\n0,0\n0.2,x\n")
    with pytest.raises(ValueError, match="bad.csv: row 2"):
        read_activation_csv(bad)
    with pytest.raises(ValueError, match="missing.csv"):
        read_activation_csv(tmp_path / "missing.csv")


# ---------------------------------------------------------------- the command


def test_simulate_speech_with_an_activation_file(tmp_path, capsys):
    """``jaxlips simulate speech --activation act.csv``: the rows drive the muscles, the run lasts to
    the last row, and the mouth opens twice (the summary's open columns per frame); a bad file is
    refused in one line."""
    import json

    from jaxlips.cli import main

    act = tmp_path / "act.csv"
    act.write_text("t,a\n" + "\n".join(f"{t},{a}" for t, a in zip(TIMES, LEVELS)) + "\n")
    out = tmp_path / "run"
    argv = ["simulate", "speech", "--resolution", "coarse", "--activation", str(act)]
    assert main(argv + ["--out", str(out)]) == 0
    summary = json.loads((out / "speech.json").read_text())
    assert summary["activation"] == {"t": list(TIMES), "a": list(LEVELS)} and summary["rise"] is None
    assert summary["frames"] == round(TIMES[-1] * 60)
    opened = np.asarray(summary["open_columns_per_frame"]) > 0
    assert np.sum(np.diff(opened.astype(int)) == 1) == 2  # two openings
    bad = tmp_path / "bad.csv"
    bad.write_text("t,a\n0,0\n0.1,-1\n")
    capsys.readouterr()
    assert main(argv[:-1] + [str(bad)]) != 0
    err = capsys.readouterr().err.strip()
    assert ">= 0" in err and len(err.splitlines()) == 1, err


def test_the_speech_preset_opens_three_times(coarse):
    from jaxlips.lips.presets import scenario_scene

    scene, sc = scenario_scene("speech", coarse)
    cols = _open_columns(simulate(scene, sc.duration))
    starts = np.flatnonzero(np.diff((cols > 0).astype(int)) == 1)
    assert len(starts) == 3, cols


def test_the_rectified_spline_follows_its_spline_above_zero_and_closes_below():
    c = np.array([0.0, 0.0, 1.0, 1.0, 1.0, -0.2, -0.2, -0.2, 0.0, 0.0])
    act = ActivationCurve.rectified_spline(0.0, 0.1, c, dtype=jnp.float64)
    spline = ActivationCurve.spline(0.0, 0.1, c - c.min(), dtype=jnp.float64)  # the same basis, shifted >= 0
    assert float(act(0.3)) == pytest.approx(float(spline(0.3)) + c.min(), rel=1e-3)  # a ≈ s where s ≫ w
    assert 0 < float(act(0.6)) < 1e-6  # s ≈ −0.2: closed
    with pytest.raises(ValueError, match="width"):
        ActivationCurve.rectified_spline(0.0, 0.1, c, width=0.0)
