"""The TLED solver against NiftySim's own CPU runs (``shared/reference/niftysim``), in float64."""

from __future__ import annotations

import numpy as np
import pytest

from jaxlips import internal_force, lumped_mass, read_niftysim, simulate_model

MODELS = ["single_hex_guide", "single_hex_uniaxial", "cubehex10", "block_compress"]


def _load(shared, name):
    model = read_niftysim(shared("reference", "niftysim", "models", f"{name}.xml"))
    return model, model.to_tled(dtype=np.float64)


def _out(shared, name, kind):
    return np.loadtxt(shared("reference", "niftysim", "outputs", f"{name}_{kind}.txt"), comments="#", ndmin=2)


@pytest.mark.parametrize("name", MODELS)
def test_lumped_mass(shared, name):
    _, model = _load(shared, name)
    ref = _out(shared, name, "mass")
    assert np.array_equal(ref[:, 0], np.arange(model.num_nodes))
    mass = np.asarray(lumped_mass(model))
    rel = np.abs(mass - ref[:, 1]) / ref[:, 1]
    # Our masses are exact (float64 trilinear volumes). NiftySim computes its volumes in float32
    # from absolute coordinates, so nodes far from the origin carry up to ~6e-5 of rounding in the
    # reference itself (it grows with |X| / element size; see the closing note of issue 2). We ask
    # 1e-6 for the total, for the typical node (median) and for every node of the single-hex
    # models, and 1e-4 for the worst node of the larger meshes.
    assert abs(mass.sum() - ref[:, 1].sum()) / ref[:, 1].sum() < 1e-6
    assert np.median(rel) < 1e-6
    assert rel.max() < (1e-6 if model.num_elements == 1 else 1e-4)


@pytest.mark.parametrize("name", MODELS)
def test_internal_force_at_saved_frames(shared, name):
    _, model = _load(shared, name)
    hist = _out(shared, name, "hist")
    frames = np.unique(hist[:, 0])
    assert len(frames) >= 5
    f_scale = np.abs(hist[:, 6:9]).max()
    worst = 0.0
    for step in frames:
        rows = hist[hist[:, 0] == step]
        order = np.argsort(rows[:, 2])
        u, f_ref = rows[order, 3:6], rows[order, 6:9]
        f = np.asarray(internal_force(model, u))
        worst = max(worst, np.abs(f - f_ref).max() / f_scale)
    assert worst < 1e-4, worst


@pytest.mark.parametrize("name", MODELS)
def test_final_displacements(shared, name):
    nifty, model = _load(shared, name)
    ref = _out(shared, name, "U_final")
    traj = simulate_model(model)  # NiftySim's N + 1 updates
    assert int(traj.first_nonfinite_step) == -1
    u = np.asarray(traj.u_final)
    scale = np.abs(ref[:, 1:]).max()
    assert np.abs(u - ref[:, 1:]).max() < 2e-4 * scale


def test_native_output_files_agree(shared):
    """NiftySim's own U.txt (rows 3·node+dof, column j at time ((j+1)·Freq+1)·Δt) for the uniaxial hex."""
    nifty, model = _load(shared, "single_hex_uniaxial")
    native = np.loadtxt(shared("reference", "niftysim", "outputs", "single_hex_uniaxial_native_U.txt"), ndmin=2)
    freq = 10
    traj = simulate_model(model, nifty.num_updates, save_every=1)
    u_all = np.asarray(traj.u)  # after update k+1 at index k
    n_cols = native.shape[1]
    ours = np.stack([u_all[(j + 1) * freq].reshape(-1) for j in range(n_cols)], axis=1)
    assert np.abs(ours - native).max() < 2e-4 * np.abs(native).max()


def test_float32_run_reproduces_reference(shared):
    nifty = read_niftysim(shared("reference", "niftysim", "models", "cubehex10.xml"))
    u = np.asarray(simulate_model(nifty.to_tled(dtype=np.float32)).u_final)
    assert u.dtype == np.float32
    ref = _out(shared, "cubehex10", "U_final")[:, 1:]
    assert np.abs(u - ref).max() < 2e-4 * np.abs(ref).max()


def test_float32_matches_float64_on_large_mesh(shared):
    """Regression: jax 0.10's YNNPACK reduce fusion gave O(1) errors in float32 at 25,600 elements."""
    nifty = read_niftysim(shared("reference", "niftysim", "models", "timing_40x40x16.xml"))
    rng = np.random.default_rng(0)
    u = rng.normal(0.0, 2e-5, (len(nifty.nodes), 3))
    f64 = np.asarray(internal_force(nifty.to_tled(dtype=np.float64), u))
    f32 = np.asarray(internal_force(nifty.to_tled(dtype=np.float32), u.astype(np.float32)))
    assert np.abs(f32 - f64).max() < 1e-4 * np.abs(f64).max()


def test_the_fusion_workaround_holds_under_the_corpus_workers_flags(shared):
    """Regression: with the corpus workers' XLA_FLAGS (and a word that is not a --flag in them, which
    makes XLA ignore the rest), importing jaxlips must still turn the YNNPACK reduce fusion off:
    float32 forces on the 25,600-element mesh match float64 in a fresh process. (The workers' flags
    used to end in such a word, and the fusion's option, appended after it, was ignored.)"""
    import os
    import subprocess
    import sys

    from fitting.corpus import WORKER_ENV

    model = shared("reference", "niftysim", "models", "timing_40x40x16.xml")
    code = (
        "import sys, numpy as np\n"
        "from jaxlips import internal_force, read_niftysim\n"
        "n = read_niftysim(sys.argv[1]); u = np.random.default_rng(0).normal(0.0, 2e-5, (len(n.nodes), 3))\n"
        "f64 = np.asarray(internal_force(n.to_tled(dtype=np.float64), u))\n"
        "f32 = np.asarray(internal_force(n.to_tled(dtype=np.float32), u.astype(np.float32)))\n"
        "print(np.abs(f32 - f64).max() / np.abs(f64).max())\n"
    )
    for flags in (WORKER_ENV["XLA_FLAGS"], WORKER_ENV["XLA_FLAGS"] + " not_a_flag=1"):
        env = {**os.environ, **WORKER_ENV, "XLA_FLAGS": flags, "JAX_ENABLE_X64": "1"}
        out = subprocess.run([sys.executable, "-c", code, str(model)], env=env, capture_output=True, text=True,
                             timeout=300)
        assert out.returncode == 0, out.stderr[-2000:]
        assert float(out.stdout.split()[-1]) < 1e-4, (flags, out.stdout)
