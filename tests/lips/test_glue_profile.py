"""The glue profile along the mouth line: its basis, the tabulated and the fitted profile, the command."""

from __future__ import annotations

import json

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlips.lips.glue_profile import (GlueProfile, profile_basis, profile_glue, profile_penalty, profile_penalty_rows,
                                       read_glue_profile_csv)
from jaxlips.lips.mesh import mouth_mesh
from jaxlips.lips.presets import scenario_scene


@pytest.fixture(scope="module")
def mesh():
    return mouth_mesh("coarse")


@pytest.mark.parametrize("symmetric", [False, True])
def test_basis_sums_to_one_and_a_constant_is_flat(symmetric):
    x = np.linspace(-1, 1, 101)
    b = profile_basis(x, 5, symmetric=symmetric)
    assert b.shape == (101, 5) and np.all(b >= 0)
    np.testing.assert_allclose(b.sum(1), 1.0, atol=1e-12)  # also near the ends (rows renormalised)
    if symmetric:
        np.testing.assert_allclose(b, b[::-1], atol=1e-12)  # left and right tied
    with pytest.raises(ValueError, match="at least 2"):
        profile_basis(x, 1)


def test_a_fitted_profile_keeps_the_glue_strength_as_its_mean(mesh):
    """Flat (c = 0) is today's uniform glue; any c moves the glue along the line but keeps its mean
    over the glued elements at the glue strength; the symmetric profile is symmetric in x."""
    scene, _ = scenario_scene("single", mesh, hard=False)
    flat = scene.with_glue_profile(6)
    np.testing.assert_allclose(np.asarray(flat.glue), np.asarray(scene.glue), rtol=1e-6)
    bumped = eqx.tree_at(lambda s: s.glue_profile.coefficients, flat, jnp.asarray([0, 0, 0.8, 0.8, 0, 0.0]))
    g = np.asarray(bumped.glue)
    assert np.mean(g) == pytest.approx(float(scene.glue_strength), rel=1e-5)
    x = np.asarray(mesh.saliva_position)
    assert g[np.abs(x) < 0.2].min() > 1.5 * g[np.abs(x) > 0.6].max()  # stronger at the centre
    sym = scene.with_glue_profile(3, symmetric=True)
    sym = eqx.tree_at(lambda s: s.glue_profile.coefficients, sym, jnp.asarray([0.5, -0.2, 0.3]))
    gs, order = np.asarray(sym.glue), np.argsort(x)
    np.testing.assert_allclose(np.sort(gs[x < 0]), np.sort(gs[x > 0]), rtol=1e-5)
    np.testing.assert_allclose(gs[order], gs[order][::-1], rtol=1e-5)
    # the report's grid: at x beyond the glued span, the value at its end
    p = np.asarray(bumped.glue_profile.at(np.linspace(-1, 1, 41)))
    assert p.shape == (41,) and p[0] == pytest.approx(p[1], rel=1e-6)


def test_profile_penalty_rows():
    c = jnp.asarray([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(np.asarray(profile_penalty(c, 0.5)), [0, 0, 1.5])  # a line is smooth; its mean
    np.testing.assert_allclose(np.asarray(profile_penalty(jnp.asarray([1.0, -1.0, 1.0]), 0.5)), [2.0, 1 / 3])
    for n in (2, 3, 6):
        assert profile_penalty(jnp.zeros(n)).shape == (profile_penalty_rows(n),)


def test_a_tabulated_profile_sets_the_glue(mesh):
    x = np.asarray(mesh.saliva_position)
    strength, pattern = profile_glue(mesh, [-1, 0, 1], [0.04, 0.16, 0.04])
    g = strength * pattern
    np.testing.assert_allclose(g, 0.04 + 0.12 * (1 - np.abs(x)), rtol=1e-12)  # linear in between
    assert strength == pytest.approx(np.mean(g))
    scene, sc = scenario_scene("double", mesh, glue_profile=([-1, 1], [0.1, 0.1]))  # replaces the patch
    np.testing.assert_allclose(np.asarray(scene.glue), 0.1, rtol=1e-6)
    assert sc.glue_strength == pytest.approx(0.1)
    for bad, match in ((([0, -0.5], [1, 1]), "increasing"), (([-2, 1], [1, 1]), r"\[-1, 1\]"),
                       (([-1, 1], [1, -1]), ">= 0"), (([-1, 1], [0, 0]), "0 on every")):
        with pytest.raises(ValueError, match=match):
            profile_glue(mesh, *bad)
    with pytest.raises(ValueError, match="sticky scenario"):
        scenario_scene("nonsticky", mesh, glue_profile=([-1, 1], [0.1, 0.1]))


def test_profile_csv_rows(tmp_path):
    good = tmp_path / "profile.csv"
    good.write_text("x,g\n-1,0.05\n0,0.2\n1,0.05\n")
    x, g = read_glue_profile_csv(good)
    np.testing.assert_array_equal(x, [-1, 0, 1])
    np.testing.assert_array_equal(g, [0.05, 0.2, 0.05])
    bad = tmp_path / "bad.csv"
    bad.write_text("x,g\n0,0\n0.2,y\n")
    with pytest.raises(ValueError, match="bad.csv: row 2"):
        read_glue_profile_csv(bad)


def test_simulate_with_a_glue_profile_file(tmp_path, capsys):
    """``jaxlips simulate single --glue-profile profile.csv``: the glue per element is the table's,
    recorded in the summary; with --glue-strength it is refused in one line."""
    from jaxlips.cli import main

    prof = tmp_path / "profile.csv"
    prof.write_text("x,g\n-1,0.05\n0,0.2\n1,0.05\n")
    out = tmp_path / "runs"
    rc = main(["simulate", "single", "--resolution", "coarse", "--duration", "0.05", "--glue-profile", str(prof),
               "--out", str(out)])
    assert rc == 0
    doc = json.loads((out / "single.json").read_text())
    x = np.asarray(doc["saliva_position"])
    np.testing.assert_allclose(doc["glue_per_element"], 0.05 + 0.15 * (1 - np.abs(x)), rtol=1e-6)
    assert doc["glue_profile"] == {"x": [-1.0, 0.0, 1.0], "g": [0.05, 0.2, 0.05]}
    capsys.readouterr()
    rc = main(["simulate", "single", "--resolution", "coarse", "--glue-profile", str(prof), "--glue-strength", "0.1"])
    err = capsys.readouterr().err
    assert rc != 0 and "not both" in err and "Traceback" not in err


def test_glue_profile_is_a_parameter_of_a_scene_with_one(mesh):
    scene, _ = scenario_scene("single", mesh, hard=False)
    with pytest.raises(ValueError, match="with_glue_profile"):
        scene.parameters(["glue_profile"])
    prof = scene.with_glue_profile(4)
    assert isinstance(prof.glue_profile, GlueProfile)
    c = prof.with_parameters(glue_profile=jnp.asarray([0.1, 0.2, 0.3, 0.4])).parameters(["glue_profile"]).glue_profile
    np.testing.assert_allclose(np.asarray(c), [0.1, 0.2, 0.3, 0.4], rtol=1e-6)
