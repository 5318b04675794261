"""The time step set by the tissue: the slit row's selective mass scaling against the reference.

The ``"scaled"`` formulation (:mod:`jaxlips.lips.slit_inertia`) adds inertia to the relative motion of the
slit row's node pairs only. Checked here: the mass matrix keeps every translation's mass; the 2×2
closed-form update is the exact solve; the power-iteration stable steps of the table; the default
steps; stability over the corners of the fit's parameter range; agreement with the reference
(Δt = 1e-5 s, float64) on the coarse mesh; the ``--reference`` switch and the summary's fields.
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitting import soft_curves
from jaxlips import (
    count_openings,
    frame_time_step,
    lumped_mass,
    make_scene,
    mouth_mesh,
    open_segments,
    scenario_scene,
    simulate,
    stable_time_step,
)
from jaxlips.cli.simulate import add_parser
from jaxlips.fem.integrator import central_difference_coefficients
from jaxlips.lips.constants import BREAK_FILTER_TIME
from jaxlips.lips.mesh import RESOLUTIONS
from jaxlips.lips.presets import PAPER_DOUBLE, broken_time, zipper_inversions
from jaxlips.lips.slit_inertia import apply_mass, correct_update, solve_mass
from jaxlips.lips.timestep import DEFAULT_DT, REFERENCE_DT, STABLE_DT, default_time_step


@pytest.fixture(scope="module")
def coarse():
    return mouth_mesh("coarse")


# ---------------------------------------------------------------- the pair blocks


def test_zipper_inversions_count_pairs_broken_in_opposite_orders():
    assert zipper_inversions([3, 5, -1, 5], [3, 5, -1, 5]) == 0
    assert zipper_inversions([3, 5, 5, 7], [3, 5, 6, 6]) == 0  # ties are no order
    assert zipper_inversions([3, 5, 7], [3, 7, 5]) == 1
    assert zipper_inversions([3, -1], [4, 2]) == 1  # a never-broken element breaks last


def test_pairs_join_each_lower_node_to_the_node_above(coarse):
    pairs, slit, pair_of = coarse.slit_pairs()
    dy = coarse.nodes[pairs[:, 1], 1] - coarse.nodes[pairs[:, 0], 1]
    np.testing.assert_allclose(dy, coarse.saliva_thickness, rtol=1e-12)
    np.testing.assert_array_equal(coarse.nodes[pairs[:, 1], [0]], coarse.nodes[pairs[:, 0], [0]])
    assert set(coarse.saliva_elements) <= set(slit)
    extra = np.setdiff1d(slit, coarse.saliva_elements)
    # the rest of the slit row is its tissue beyond the corners: side columns on both sides, every layer
    _, _, nz = coarse.grid_shape
    assert len(extra) == 2 * RESOLUTIONS["coarse"].side_columns * nz
    assert np.all(np.abs(coarse.nodes[coarse.elements[extra]][..., 0]).min(1) >= coarse.mouth_width / 2 - 1e-12)
    assert pair_of.shape == (len(slit), 4) and pair_of.max() == len(pairs) - 1


def test_mass_matrix_keeps_translations_and_its_inverse_is_exact(coarse):
    scene = make_scene(coarse, dtype=jnp.float64)
    mass = lumped_mass(scene.model)
    beta = scene.inertia.beta(scene.initial_damage)
    assert float(beta.min()) > 0 and float(beta.max()) > 0.5 * float(mass[scene.inertia.upper].max())
    for axis in range(3):  # any rigid translation has exactly the lumped masses
        v = jnp.zeros((3, coarse.num_nodes)).at[axis].set(1.0)
        np.testing.assert_allclose(apply_mass(scene.inertia, beta, mass, v), mass * v, rtol=1e-13)
    v = jax.random.normal(jax.random.PRNGKey(0), (3, coarse.num_nodes), jnp.float64)
    np.testing.assert_allclose(solve_mass(scene.inertia, beta, mass, apply_mass(scene.inertia, beta, mass, v)), v,
                               rtol=1e-10, atol=1e-12)
    # broken saliva: no added inertia left on the saliva's pairs (only the tissue beyond the corners)
    broken = scene.inertia.beta(jnp.ones_like(scene.initial_damage))
    tissue_pairs = np.unique(np.asarray(scene.inertia.pair_of)[np.asarray(scene.inertia.saliva_index) < 0])
    assert np.all(np.asarray(broken)[np.setdiff1d(np.arange(len(broken)), tissue_pairs)] == 0)


def test_closed_form_update_solves_the_block_system(coarse):
    """u⁺ from :func:`correct_update` satisfies (M/Δt² + αD/2Δt) u⁺ = R − F + 2M u/Δt² − (M/Δt² − αD/2Δt) u⁻."""
    scene = make_scene(coarse, dtype=jnp.float64)
    dt, alpha = scene.dt, float(scene.model.damping)
    mass = lumped_mass(scene.model)
    beta = scene.inertia.beta(scene.initial_damage) * 3.7  # any β
    k = jax.random.split(jax.random.PRNGKey(1), 3)
    u, u_prev, rhs = (jax.random.normal(kk, (3, coarse.num_nodes), jnp.float64) for kk in k)  # rhs = R − F
    a = 1.0 / (mass / dt**2 + alpha * mass / (2 * dt))
    b = 2.0 * mass * a / dt**2
    c = alpha * mass * a / (2 * dt) - b / 2
    for mine, integrator in zip((a, b, c), central_difference_coefficients(mass, alpha, dt)):
        np.testing.assert_allclose(integrator, mine, rtol=1e-14)
    lumped = a * rhs + b * u + c * u_prev
    u_next = correct_update(scene.inertia, beta, lumped, u, u_prev, a, dt)
    m = lambda v: apply_mass(scene.inertia, beta, mass, v)  # noqa: E731
    lhs = m(u_next) / dt**2 + alpha * mass * u_next / (2 * dt)
    right = rhs + 2 * m(u) / dt**2 - m(u_prev) / dt**2 + alpha * mass * u_prev / (2 * dt)
    np.testing.assert_allclose(lhs, right, rtol=1e-9, atol=1e-9 * float(jnp.abs(right).max()))


# ---------------------------------------------------------------- the time step


def test_default_steps_are_set_by_the_tissue_and_at_least_1e4():
    for name, dt_max in DEFAULT_DT.items():
        mesh = mouth_mesh(name)
        assert default_time_step(mesh) == dt_max
        assert default_time_step(mesh, "reference") == 1e-5
        for fps in (60.0, 25.0, 30.0):
            dt, _ = frame_time_step(fps, dt_max)
            assert dt >= 1e-4, (name, fps, dt)
            assert dt <= 0.76 * STABLE_DT["scaled"][name]
    assert DEFAULT_DT["coarse"] >= 1.85e-4


@pytest.mark.parametrize("formulation", ["scaled", "reference"])
def test_stable_step_table_matches_the_power_iteration(coarse, formulation):
    scene = make_scene(coarse, dtype=jnp.float64, formulation=formulation)
    assert stable_time_step(scene) == pytest.approx(STABLE_DT[formulation]["coarse"], rel=0.02)
    # the scaled scene is stable at 4x the reference's largest step, the reference is not
    assert STABLE_DT["scaled"]["coarse"] > 3.5 * STABLE_DT["reference"]["coarse"]


def test_medium_stable_step(coarse):
    scene = make_scene(mouth_mesh("medium"), dtype=jnp.float32)
    assert stable_time_step(scene, iterations=300) == pytest.approx(STABLE_DT["scaled"]["medium"], rel=0.03)


#: The corners of the range the fit's start search and Levenberg–Marquardt explore (log grids of
#: 0.45x–2.2x around starts 2x off the truth, and LM's steps beyond): glue 0.02–0.5, evaporation rate
#: 1–1000 /s, muscle gain 20–200 m/s², λ_max 1.2–3. (At a gain of 250 the reference itself inverts
#: elements at t = 0.286 s, at Δt = 2e-5 s, and the scaled one at the same instant at every step from
#: 2e-5 to 1.9e-4 s: the pull, not the step, is out of the model's range there.)
CORNERS = [(g, phi, gain, lam) for g in (0.02, 0.5) for phi in (1.0, 1000.0) for gain in (20.0, 200.0) for lam in (1.2, 3.0)]


def test_stable_over_the_corners_of_the_parameter_range(coarse):
    """Smooth damage, float32, default step, 0.8 s (the lips open, the layer breaks or holds): finite,
    and no energy growth: the frame-to-frame motion at the end is no larger than its largest earlier value."""
    base, _ = scenario_scene("single", coarse, hard=False, dtype=jnp.float32)

    @jax.jit
    def run(p):
        s = base.with_parameters(glue_strength=p[0], evaporation_rate=p[1], muscle_gain=p[2], lambda_max=p[3])
        tr = simulate(s, n_frames=48, check_finite=False)
        return tr.u, tr.first_nonfinite_step

    for p in CORNERS:
        u, bad = run(jnp.asarray(p, jnp.float32))
        u = np.asarray(u)
        assert int(bad) < 0 and np.all(np.isfinite(u)), p
        assert np.abs(u).max() < 0.04, p  # the mouth is 5 cm wide
        motion = np.abs(np.diff(u, axis=0)).max(axis=(1, 2))
        assert motion[-3:].max() <= motion[:-3].max() + 1e-7, p


def test_paper_mesh_is_stable_at_the_strongest_pull():
    """Gain 150 on the paper mesh (at 200 the reference inverts elements at t = 0.219 s, Δt = 2e-5 s,
    and the scaled scene at the same instant at Δt = 5e-5 s: out of the model's range, not the step's)."""
    mesh = mouth_mesh("paper")
    scene, _ = scenario_scene("single", mesh, hard=False, dtype=jnp.float32, muscle_gain=150.0, lambda_max=1.2,
                              glue_strength=0.02, evaporation_rate=1000.0)
    tr = simulate(scene, n_frames=30)
    assert np.all(np.isfinite(np.asarray(tr.u))) and np.abs(np.asarray(tr.u)).max() < 0.04


# ---------------------------------------------------------------- against the reference (float64)

#: frames compared with the reference: 0.4 s at 60 fps, through every preset's breaking and opening
REFERENCE_FRAMES = 24


@pytest.fixture(scope="module")
def pairs_of_runs(coarse):
    out = {}
    for name in ("nonsticky", "single", "double"):
        for form in ("reference", "scaled"):
            for hard in (True, False):
                # the paper's double (one ramp): two openings and their merge within the 24 frames (the
                # preset's time course holds the bridge to frame ~45, twice the reference's cost)
                scene, _ = scenario_scene(PAPER_DOUBLE if name == "double" else name, coarse, dtype=jnp.float64,
                                          formulation=form, hard=hard)
                tr = simulate(scene, n_frames=REFERENCE_FRAMES)
                out[name, form, hard] = (scene, jax.tree.map(np.asarray, tr))
    return out


@pytest.mark.parametrize("name", ["nonsticky", "single", "double"])
def test_hard_switch_zipper_matches_the_reference(pairs_of_runs, name):
    (sr, r), (ss, s) = pairs_of_runs[name, "reference", True], pairs_of_runs[name, "scaled", True]
    assert sr.dt == pytest.approx(1e-5, rel=1e-3) and ss.dt >= 1e-4
    fr, _ = broken_time(r.damage, r.time)
    fs, _ = broken_time(s.damage, s.time)
    np.testing.assert_array_equal(fr >= 0, fs >= 0)
    assert zipper_inversions(fr, fs) == 0  # the same zipper order (a column may tie with its neighbour)
    assert np.abs(fr - fs).max() <= 1
    cr = count_openings(open_segments(sr, r.gap, r.damage))
    cs = count_openings(open_segments(ss, s.gap, s.damage))
    if name == "double":  # the same two openings, and their merge, within one frame
        two_r, two_s = np.flatnonzero(cr == 2), np.flatnonzero(cs == 2)
        assert len(two_r) and len(two_s) and abs(two_r[0] - two_s[0]) <= 1 and abs(two_r[-1] - two_s[-1]) <= 1
    assert np.abs(np.flatnonzero(cr > 0)[0] - np.flatnonzero(cs > 0)[0]) <= 1


def _curves(mesh, scene, tr):
    return soft_curves(mesh, *tr.with_rest())


#: Largest per-frame difference of the soft curves allowed against the reference (width, height over
#: W; area over W²), smooth damage, coarse mesh, 24 frames: the issue's 0.01 / 0.01 / 0.002 for every
#: preset. Measured (float64): nonsticky 0 / 0 / 0, single 0.0010 / 0.0032 / 0.0014, the paper's double
#: 0.0040 / 0.0014 / 0.0004 (with the raw stretch and the damage acting a step late: single 0.141 /
#: 0.034 / 0.0115, double 0.008 / 0.071 / 0.0196; see jaxlips.lips.saliva and benchmarks/bench_timestep.py).
SOFT_TOLERANCE = (0.01, 0.01, 0.002)


@pytest.mark.parametrize("name", ["nonsticky", "single", "double"])
def test_smooth_soft_curves_follow_the_reference(coarse, pairs_of_runs, name):
    a = _curves(coarse, *pairs_of_runs[name, "reference", False])
    b = _curves(coarse, *pairs_of_runs[name, "scaled", False])
    tw, th, ta = SOFT_TOLERANCE
    assert np.abs(a.width - b.width).max() <= tw
    assert np.abs(a.height - b.height).max() <= th
    assert np.abs(a.area - b.area).max() <= ta
    # and the opened mouth settles to the same shape
    assert abs(a.height[-1] - b.height[-1]) <= 0.01 and abs(a.width[-1] - b.width[-1]) <= 0.01


# ---------------------------------------------------------------- the command line


@pytest.mark.parametrize("reference", [False, True])
def test_simulate_records_its_formulation_and_step(tmp_path, reference):
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    argv = ["simulate", "single", "--resolution", "coarse", "--duration", "0.05", "--out", str(tmp_path)]
    args = parser.parse_args(argv + (["--reference"] if reference else []))
    assert args.func(args) == 0
    summary = json.loads((tmp_path / "single.json").read_text())
    assert summary["formulation"] == ("reference" if reference else "scaled")
    dt, steps = frame_time_step(60.0, REFERENCE_DT if reference else DEFAULT_DT["coarse"])
    assert summary["dt"] == pytest.approx(dt, rel=1e-9) and summary["steps_per_frame"] == steps
    # the step is the largest one below the formulation's limit that divides the 60 fps frame period
    assert steps == int(np.ceil((1 / 60) / (REFERENCE_DT if reference else DEFAULT_DT["coarse"]) - 1e-9))
    assert dt == pytest.approx(1 / 60 / steps, rel=1e-12)
    assert summary["stable_dt_estimate"] == STABLE_DT[summary["formulation"]]["coarse"]
    for key in ("saliva_broken_frame", "max_opening_per_frame", "wall_time_s", "steps_per_frame"):
        assert key in summary
    assert summary["break_filter_time"] == pytest.approx(BREAK_FILTER_TIME)  # both formulations break alike


def test_simulate_rise_sets_the_activation_ramp(tmp_path):
    """``--rise`` renders a preset with another activation ramp (the fit's 1 s): the scene's ramp,
    recorded in the summary (the default is the presets' 0.25 s); a ramp ≤ 0 is refused."""
    from jaxlips.errors import JaxlipsError

    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    argv = ["simulate", "single", "--resolution", "coarse", "--duration", "0.05", "--out", str(tmp_path)]
    args = parser.parse_args(argv + ["--rise", "1.0"])
    assert args.func(args) == 0
    summary = json.loads((tmp_path / "single.json").read_text())
    assert summary["rise"] == 1.0
    args = parser.parse_args(argv)
    assert args.func(args) == 0
    assert json.loads((tmp_path / "single.json").read_text())["rise"] == 0.25
    with pytest.raises(JaxlipsError, match="--rise must be positive"):
        bad = parser.parse_args(argv + ["--rise", "0"])
        bad.func(bad)
