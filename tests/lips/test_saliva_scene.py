"""The sticky-lip model: saliva breaking, moisture, muscles, scenes and the paper's presets.

Coarse mesh, short runs. Scenario behaviour in float32 (as the CLI runs), gradients
in float64 against central finite differences.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlips import count_openings, frame_time_step, mouth_mesh, open_segments, scenario_scene, simulate
from jaxlips.lips.presets import PAPER_DOUBLE
from jaxlips.cli.simulate import add_parser
from jaxlips.lips.constants import GLUE_STRENGTH, PATCH_GLUE_STRENGTH, VISIBLE_GAP
from jaxlips.lips.moisture import Moisture, moisture_at, stickiness
from jaxlips.lips.muscles import Muscle, activation, default_muscles, muscle_weights
from jaxlips.lips.saliva import break_threshold, central_patch, damage_update, glue_pattern, layer_stretch


@pytest.fixture(scope="module")
def coarse():
    return mouth_mesh("coarse")


def _open(gap):
    return np.asarray(gap) > VISIBLE_GAP


def _intervals(row):
    """Open intervals (start, stop) of a boolean row."""
    out, start = [], None
    for i, v in enumerate(list(row) + [False]):
        if v and start is None:
            start = i
        elif not v and start is not None:
            out.append((start, i))
            start = None
    return out


@pytest.fixture(scope="module")
def runs(coarse):
    out = {}
    for name, dur in (("nonsticky", 0.3), ("single", 0.35), ("double", 0.35)):
        # the paper's double (one ramp): its mechanics in 0.35 s (the preset's own time course holds
        # the bridge to frame ~45: test_the_double_preset_holds_its_bridge_to_frames_40_to_50)
        scene, _ = scenario_scene(PAPER_DOUBLE if name == "double" else name, coarse)
        tr = simulate(scene, dur)
        out[name] = (scene, {k: np.asarray(getattr(tr, k)) for k in ("gap", "damage", "time", "moisture")})
    return out


# ---------------------------------------------------------------- units


def test_frame_time_step_divides_the_frame_period():
    dt, n = frame_time_step(60.0)
    assert n == 1667 and dt <= 1e-5 and abs(n * dt - 1 / 60) < 1e-15
    dt, n = frame_time_step(50.0)
    assert n == 2000 and abs(dt - 1e-5) < 1e-18
    with pytest.raises(ValueError):
        frame_time_step(0.0)


def test_moisture_exact_in_hard_limit_and_smooth_close():
    m = Moisture.make(100.0, 100.0, 250.0, dtype=jnp.float64)
    t = jnp.linspace(0.0, 1.0, 101)
    exact = np.maximum(100.0 - 250.0 * np.asarray(t), 0.0)
    np.testing.assert_array_equal(np.asarray(moisture_at(m, t, hard=True)), exact)
    soft = np.asarray(moisture_at(m, t))
    assert np.abs(soft - exact).max() < 1.0 * np.log(2) + 1e-12  # w ln 2 at the kink, w = 1
    assert np.abs(soft - exact)[np.asarray(t) < 0.3].max() < 1e-9
    s = np.asarray(stickiness(jnp.array([0.0, 50.0, 100.0, 150.0]), 100.0))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0, 1.5 * np.exp(-0.5)], rtol=1e-12)
    # first-order effect of drying just below critical (the evaporation rate is identifiable)
    ds = jax.grad(lambda m: stickiness(m, 100.0))(jnp.asarray(99.0))
    assert float(ds) == pytest.approx(0.01)


def test_damage_is_irreversible_and_hard_limit_is_a_switch():
    d = jnp.array([0.0, 0.7, 1.0])
    lam_c = break_threshold(jnp.array([0.1, 0.1, 0.1]), 1.0, 2.0)
    np.testing.assert_allclose(np.asarray(lam_c), 1.1)
    low = damage_update(d, jnp.array([1.0, 1.0, 1.0]), lam_c, 0.002)
    assert np.all(np.asarray(low) >= np.asarray(d)) and float(low[0]) < 1e-12
    hard = damage_update(jnp.zeros(3), jnp.array([1.05, 1.1001, 1.3]), lam_c, 0.002, hard=True)
    np.testing.assert_array_equal(np.asarray(hard), [0.0, 1.0, 1.0])
    # smooth -> hard as tau -> 0
    soft = damage_update(jnp.zeros(3), jnp.array([1.05, 1.1001, 1.3]), lam_c, 1e-7)
    np.testing.assert_allclose(np.asarray(soft), [0.0, 1.0, 1.0], atol=1e-6)


def test_layer_stretch_is_norm_of_F_N_and_has_finite_gradient_at_zero():
    rng = np.random.default_rng(0)
    f = rng.normal(size=(4, 3, 3))
    n = rng.normal(size=(4, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    lam = layer_stretch(jnp.asarray(np.moveaxis(f, 0, -1)), jnp.asarray(n))
    np.testing.assert_allclose(np.asarray(lam), np.linalg.norm(np.einsum("sij,sj->si", f, n), axis=1), rtol=1e-12)
    g = jax.grad(lambda a: layer_stretch(a * jnp.zeros((3, 3, 1)), jnp.asarray(n[:1])).sum())(1.0)
    assert np.isfinite(g)


def test_glue_fields(coarse):
    s = len(coarse.saliva_elements)
    np.testing.assert_array_equal(glue_pattern(coarse), np.ones(s))
    np.testing.assert_array_equal(glue_pattern(coarse, "uniform"), np.ones(s))
    g = GLUE_STRENGTH * glue_pattern(coarse, "central")
    x = coarse.saliva_position
    np.testing.assert_allclose(np.unique(g), [0.08, 0.18], rtol=1e-12)
    patch = central_patch(coarse)
    assert patch.any() and not patch.all()
    np.testing.assert_allclose(g[patch], PATCH_GLUE_STRENGTH, rtol=1e-12)
    np.testing.assert_allclose(g[~patch], GLUE_STRENGTH, rtol=1e-12)
    assert np.all(np.abs(x[patch]) < np.abs(x[~patch]).min())
    np.testing.assert_array_equal(glue_pattern(coarse, np.arange(s) * 0.01), np.arange(s) * 0.01)
    with pytest.raises(ValueError):
        glue_pattern(coarse, np.ones(s + 1))
    with pytest.raises(ValueError):
        glue_pattern(coarse, "patchy")


def test_muscles_pull_upper_lip_up_lower_lip_down(coarse):
    ms = default_muscles(coarse, dtype=jnp.float64)
    assert len(ms.names) == 4
    p = np.asarray(ms.force_pattern(jnp.ones(coarse.num_nodes)))
    y = coarse.nodes[:, 1]
    assert np.all(p[1][y > 0] >= 0) and np.all(p[1][y < 0] <= 0) and p[1].max() > 0 and p[1].min() < 0
    assert np.abs(p[0]).max() < 1e-12 and np.abs(p[2]).max() < 1e-12
    a = np.asarray(activation(jnp.array([-1.0, 0.0, 0.125, 0.25, 1.0]), 0.0, 0.25))
    np.testing.assert_allclose(a, [0, 0, 0.5, 1, 1])
    w = muscle_weights(np.array([[0, 0.5, 0], [0, 0.5, 2.0], [0, 2, 0]]), Muscle("m", (0, 1, 0), (0, 0, 0), 1.0))
    np.testing.assert_allclose(w, [1, 0, 0])


# ---------------------------------------------------------------- scenarios (float32)


def test_nonsticky_opens_over_almost_the_whole_width_at_once(runs):
    scene, r = runs["nonsticky"]
    op = _open(r["gap"])[:, 1:-1]  # the end entries are the corners, always closed
    first = int(np.argmax(op.any(1)))
    assert op[first + 3].mean() >= 0.8
    height = r["gap"][-1].max() / scene.mouth_width
    assert 0.15 <= height <= 0.35  # muscle calibration: ~0.2–0.3 of the width by 0.3 s


def test_single_zippers_from_the_centre_to_the_corners(runs):
    scene, r = runs["single"]
    op = _open(r["gap"])
    c = op.shape[1]
    first = np.where(op.any(0), op.argmax(0), 10**6)
    inner = first[1:-1]
    mid = (c - 1) / 2
    dist = np.abs(np.arange(1, c - 1) - mid)
    centre = inner[dist == dist.min()].min()
    outer = inner[dist == dist.max()].min()
    assert centre < outer  # opens at the centre first, the corners last
    order = np.argsort(dist, kind="stable")
    assert np.all(np.diff(inner[order]) >= -1)  # monotone away from the centre (one-frame slack)
    # zippering is gradual: the first open frame is not already (almost) the whole width
    f0 = int(np.argmax(op.any(1)))
    assert op[f0, 1:-1].mean() < 0.5
    assert np.all(np.diff(r["damage"], axis=0) >= 0)  # irreversible


def test_double_has_two_openings_then_one(runs):
    scene, r = runs["double"]
    op = open_segments(scene, r["gap"], r["damage"])
    n_open = count_openings(op)
    two = np.flatnonzero(n_open == 2)
    assert two.size > 0, n_open
    later = np.flatnonzero(n_open == 1)
    assert later.size > 0 and later.max() > two.min(), n_open


def test_intact_layer_holds_broken_layer_separates(coarse):
    held, _ = scenario_scene("single", coarse, lambda_max=100.0)
    freed, _ = scenario_scene("nonsticky", coarse)
    g_held = np.asarray(simulate(held, 0.2).gap)
    g_free = np.asarray(simulate(freed, 0.2).gap)
    assert g_held.max() < 0.25 * VISIBLE_GAP
    assert g_free[-1].max() > 20 * VISIBLE_GAP


def test_evaporation_opens_earlier(coarse):
    wet, _ = scenario_scene("single", coarse, lambda_max=1.6)
    dry, _ = scenario_scene("single", coarse, lambda_max=1.6, evaporation_rate=2000.0)
    tw = np.asarray(simulate(wet, 0.3).gap)
    td = np.asarray(simulate(dry, 0.3).gap)
    fw = int(np.argmax(_open(tw).any(1))) if _open(tw).any() else 10**6
    fd = int(np.argmax(_open(td).any(1)))
    assert fd < fw  # drying below the critical moisture lowers the stickiness: the lips part sooner


def test_hard_run_moisture_is_exact(coarse):
    scene, _ = scenario_scene("single", coarse, evaporation_rate=4000.0)  # presets: hard switch
    tr = simulate(scene, 3 / 60)
    t = np.asarray(tr.time)
    s = len(coarse.saliva_elements)
    np.testing.assert_allclose(np.asarray(tr.moisture), np.maximum(100.0 - 4000.0 * t, 0.0)[:, None] * np.ones((1, s)), rtol=1e-6, atol=0)
    d = np.asarray(tr.damage)
    assert set(np.unique(d)) <= {0.0, 1.0}


# ---------------------------------------------------------------- gradients (float64)


def test_jvp_matches_central_differences(coarse):
    """Through the break (the centre opens at frame ~8, the zipper runs to frame ~12), smooth damage
    at the default temperature. The gaps are steep in the parameters (a column on the edge of
    breaking), so central differences settle only for small steps: the error must shrink from the
    larger to the smaller step and be <= 1e-4 relative there (measured, glue: 3e-2 at 1e-5, 3e-3 at
    1e-6, 3e-6 at 1e-7)."""
    base, _ = scenario_scene("single", coarse, evaporation_rate=100.0, hard=False, dtype=jnp.float64)
    frames = np.array((8, 10, 12))
    n = int(frames.max()) + 1

    g0 = float(base.glue_strength)
    assert g0 == GLUE_STRENGTH

    @jax.jit
    def measure(glue_scale, phi, lam_max):
        s = base.with_parameters(glue_strength=g0 * glue_scale, evaporation_rate=phi, lambda_max=lam_max)
        gap = simulate(s, n_frames=n).gap
        return gap[frames].sum(axis=1)

    p0 = (jnp.asarray(1.0), jnp.asarray(100.0), jnp.asarray(float(base.lambda_max)))
    f0 = np.asarray(measure(*p0))
    assert np.all(np.abs(f0) > 0)
    steps = ((1e-6, 1e-7), (1e-3, 1e-4), (1e-6, 1e-7))
    for k, hs in enumerate(steps):
        tangent = tuple(jnp.asarray(1.0 if i == k else 0.0) for i in range(3))
        _, jv = jax.jvp(measure, p0, tangent)
        jv = np.asarray(jv)
        rels = []
        for h in hs:
            up = tuple(p + (h if i == k else 0.0) for i, p in enumerate(p0))
            dn = tuple(p - (h if i == k else 0.0) for i, p in enumerate(p0))
            fd = (np.asarray(measure(*up)) - np.asarray(measure(*dn))) / (2 * h)
            assert np.linalg.norm(fd) > 0
            rels.append(np.linalg.norm(jv - fd) / np.linalg.norm(fd))
        assert rels[-1] <= 1e-4 and (rels[-1] <= rels[0] or rels[-1] < 1e-6), (k, jv, rels)  # or both at round-off


def _break_frames(scene, n):
    d = np.asarray(simulate(scene, n_frames=n).damage)
    return np.where((d > 0.5).any(0), (d > 0.5).argmax(0), -1)


def test_event_breaking_breaks_every_column_within_a_frame_of_the_hard_switch(coarse):
    """The fits' law (``event``) against the presets' hard switch, glue 0.1 and evaporation 60 /s: the
    corner columns break in the stall after the ramp, as the evaporation lowers their threshold (frames
    25–58), which the smooth law (τ = 0.03) does not reproduce (it breaks them at 12–15: checked too)."""
    kw = dict(glue_strength=0.1, evaporation_rate=60.0)
    hard = _break_frames(scenario_scene("single", coarse, **kw)[0], 60)
    event = _break_frames(scenario_scene("single", coarse, hard=False, event=True, **kw)[0], 60)
    smooth = _break_frames(scenario_scene("single", coarse, hard=False, **kw)[0], 60)
    assert (hard >= 0).sum() >= 16 and hard.max() >= 40  # the stall breaks are in the clip
    assert np.array_equal(hard < 0, event < 0)
    assert np.abs(hard - event).max() <= 1, (np.sort(hard), np.sort(event))
    assert np.abs(hard - smooth).max() >= 10  # what the event law fixes


def test_event_breaking_jvp_matches_central_differences():
    """JVP of the gaps through the zipper and the first stall break (frames 9–27) against central
    differences, float64, w.r.t. glue strength and evaporation rate: the law is continuous in the
    parameters (the break's step fraction moves with the crossing), so the differences settle at small
    steps (measured: 5e-4/8e-6 at 1e-5 relative, 5e-6/9e-8 at 1e-6)."""
    mesh = mouth_mesh("coarse")
    base, _ = scenario_scene("single", mesh, hard=False, event=True, dtype=jnp.float64)
    frames = np.array((9, 11, 13, 20, 27))

    @jax.jit
    def measure(g, phi):
        return simulate(base.with_parameters(glue_strength=g, evaporation_rate=phi), n_frames=28).gap[frames].sum(1)

    p0 = (jnp.asarray(0.1), jnp.asarray(60.0))
    for k in range(2):
        _, jv = jax.jvp(measure, p0, tuple(jnp.asarray(float(i == k)) for i in range(2)))
        h = 1e-6 * float(p0[k])
        up, dn = (tuple(p + (s * h if i == k else 0.0) for i, p in enumerate(p0)) for s in (1, -1))
        fd = (np.asarray(measure(*up)) - np.asarray(measure(*dn))) / (2 * h)
        assert np.linalg.norm(fd) > 0
        assert np.linalg.norm(np.asarray(jv) - fd) <= 1e-4 * np.linalg.norm(fd), (k, jv, fd)


# ---------------------------------------------------------------- CLI


def test_simulate_command_writes_npz_and_summary(coarse, tmp_path):
    import argparse

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    add_parser(sub)
    args = parser.parse_args(
        ["simulate", "single", "--resolution", "coarse", "--duration", "0.05", "--out", str(tmp_path),
         "--glue-strength", "0.1", "--lambda-max", "1.5", "--evaporation-rate", "1", "--initial-moisture", "90"]
    )
    assert args.func(args) == 0
    # exactly the two outputs: no temporary file left beside them (the atomic writer's .NAME.XXXX.npz)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["single.json", "single.npz"]
    data = np.load(tmp_path / "single.npz")
    frames = round(0.05 * 60.0)  # --duration at the default 60 fps
    n_saliva = len(coarse.saliva_elements)
    assert data["positions"].shape == (frames, coarse.num_nodes, 3) and data["damage"].shape == (frames, n_saliva)
    summary = json.loads((tmp_path / "single.json").read_text())
    assert summary["frames"] == frames and summary["parameters"]["glue_strength"] == 0.1
    assert summary["parameters"]["lambda_max"] == 1.5 and summary["parameters"]["initial_moisture"] == 90
    assert summary["mouth_width"] == pytest.approx(coarse.mouth_width) and len(summary["saliva_broken_frame"]) == n_saliva


@pytest.mark.parametrize("resolution", ["coarse", "paper"])
def test_the_double_preset_holds_its_bridge_to_frames_40_to_50(resolution):
    """The paper's double opening at its time (issue #16): two openings either side of the central
    bridge from early on, the bridge holding until frames 40–50 at 60 fps, then one opening, on the
    coarse and the paper mesh (the preset as it is: hard switch, float32, its two-stage activation),
    in the state and as a camera sees it (the soft metrics' count: the front-most strand; with the
    central glue 0.24 the paper mesh's front strand broke at frame 14 while the strands behind it held
    to 41, so the camera saw one opening from frame 15). The soft metrics' width and area jump at the
    merge (the paper's figures)."""
    from jaxlips import MouthOutline, profile_metrics

    mesh = mouth_mesh(resolution)
    scene, _ = scenario_scene("double", mesh)
    tr = simulate(scene, n_frames=52)
    n = count_openings(open_segments(scene, tr.gap, tr.damage))  # n[i]: frame i + 1
    outline = MouthOutline.of(mesh)
    pos, dam, _ = tr.with_rest()
    m = jax.vmap(lambda x, d: profile_metrics(outline, x, d))(jnp.asarray(pos), jnp.asarray(dam))
    seen = np.rint(np.asarray(m["count"])[1:]).astype(int)  # as n
    two = np.flatnonzero(seen == 2)
    assert len(two) >= 20 and two.min() <= 15, seen  # two openings well before the merge
    merge = int(two.max()) + 1
    assert 40 <= merge + 1 <= 50 and np.all(seen[merge:] == 1) and np.all(seen[: two.min()] == 0), seen
    assert np.all(seen[two.min():merge] == 2), seen  # the bridge holds throughout
    # the state's strands (mean over the layer's depth) tie the same two openings within a frame; on the
    # paper mesh strands behind the front still tie the corners after the merge (3 from frame 46),
    # where the camera sees one opening from corner to corner
    two_state = np.flatnonzero(n == 2)
    assert abs(two_state.min() - two.min()) <= 1 and abs(two_state.max() - two.max()) <= 1, n
    assert np.all(n[two.min() + 1:merge - 1] == 2) and np.all(n[merge + 1:] != 2), n
    w, a = np.asarray(m["width"])[1:], np.asarray(m["area"])[1:]  # as n
    dw, da = np.diff(w), np.diff(a)
    rest = lambda d, k=(merge - 1,): np.delete(np.abs(d[two.min():]), [i - two.min() for i in k]).max()  # noqa: E731
    # the width's jump at the merge is the largest change (measured: coarse 0.554 W against 0.212 the
    # frame before, as the two openings widen under the second rise; paper 0.447 against 0.148 when the
    # corners join)
    assert dw[merge - 1] > 0.2 and dw[merge - 1] > 2 * rest(dw), w
    # the area over the merge frame and the next, as the freed lips spring apart (measured on the
    # coarse mesh: 0.039 → 0.138 → 0.170 W², paper 0.022 → 0.080 → 0.147)
    assert a[merge + 1] - a[merge - 1] > 2 * rest(da, (merge - 1, merge)), a


def test_a_run_reported_in_parts_is_the_run_in_one(coarse, capsys):
    """simulate(progress=True) runs in parts (jaxlips.lips.simulate.PROGRESS_PARTS, the last padded to
    the others' length and cut): the same numbers to the bit as one run, every frame reported."""
    from jaxlips.lips.simulate import PROGRESS_PARTS

    scene, _ = scenario_scene("single", coarse)
    n = 23  # parts of 3 frames: 8 parts, one frame of padding
    one = simulate(scene, n_frames=n)
    capsys.readouterr()
    parts = simulate(scene, n_frames=n, progress=True)
    lines = [ln.strip() for ln in capsys.readouterr().err.splitlines() if "simulated frame" in ln]
    assert lines[-1] == f"simulated frame {n}/{n}" and 1 < len(lines) <= PROGRESS_PARTS, lines
    for k in ("u", "damage", "time", "gap", "moisture", "threshold", "max_stretch"):
        a, b = np.asarray(getattr(one, k)), np.asarray(getattr(parts, k))
        assert a.shape == b.shape and a.shape[0] == n and np.array_equal(a, b), k
    assert int(one.first_nonfinite_step) == int(parts.first_nonfinite_step) == -1
