"""The Gauss–Newton covariance: (JᵀJ)⁻¹ s² where the data determine the parameters, infinite where not."""

from __future__ import annotations

import numpy as np

from fitting.covariance import covariance, standard_errors


def test_matches_the_normal_equations_when_determined():
    rng = np.random.default_rng(0)
    jac, res = rng.normal(size=(40, 3)), 0.1 * rng.normal(size=40)
    ref = np.sum(res**2) / (40 - 3) * np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(covariance(jac, res, method="gauss-newton"), ref, rtol=1e-10, atol=1e-16)


def test_an_undetermined_parameter_has_an_infinite_error_not_zero():
    """A parameter the residuals do not depend on (its Jacobian column is zero, e.g. a saliva
    parameter in a window where the lips never stick): a pseudo-inverse reports SE 0, which reads
    as "known exactly"; the truth is "not determined at all"."""
    rng = np.random.default_rng(1)
    jac, res = rng.normal(size=(40, 3)), 0.1 * rng.normal(size=40)
    jac[:, 1] = 0.0
    se, corr = standard_errors(jac, res, ("a", "b", "c"), {"a": 1.0, "b": 2.0, "c": 3.0}, lambda n: False,
                               method="gauss-newton")
    assert se["b"] == np.inf
    ref = np.sum(res**2) / (40 - 3) * np.linalg.inv(jac[:, [0, 2]].T @ jac[:, [0, 2]])
    np.testing.assert_allclose([se["a"], se["c"]], np.sqrt(np.diag(ref)), rtol=1e-10)
    assert np.isnan(corr[1]).all() and np.isfinite(corr[np.ix_([0, 2], [0, 2])]).all()


def _ar1_regression(rng, t=40, rho=0.85, blocks=3):
    """y = X b + e with e AR(1) in time (ρ), the same process in each of ``blocks`` metric blocks
    (correlated 0.5 across blocks at one frame): returns the Jacobian and residuals at the LS fit,
    and the estimation error of b."""
    x = np.linspace(0, 1, t)
    design = np.concatenate([np.stack([np.ones(t), x, np.sin(3 * x)], 1) * (k + 1) for k in range(blocks)])
    shared = np.zeros(t)
    own = np.zeros((blocks, t))
    for i in range(1, t):
        shared[i] = rho * shared[i - 1] + rng.normal()
        own[:, i] = rho * own[:, i - 1] + rng.normal(size=blocks)
    e = (0.7 * shared[None] + 0.7 * own).reshape(-1)
    b_hat, *_ = np.linalg.lstsq(design, e, rcond=None)  # true b = 0
    return design, e - design @ b_hat, b_hat


def test_ar1_covers_the_truth_where_gauss_newton_and_hac_do_not():
    """Residuals correlated from frame to frame (AR(1), ρ = 0.85, 40 frames × 3 metrics), 400
    replicates with known truth: s²(JᵀJ)⁻¹ covers the truth within ±2 SE far less often than 95 %,
    Newey–West somewhat more (60 %), the AR(1) sandwich close to what it claims (86 %)."""
    rng = np.random.default_rng(7)
    hits = {"ar1": [], "hac": [], "gauss-newton": []}
    for _ in range(400):
        jac, res, err = _ar1_regression(rng)
        for m in hits:
            se = np.sqrt(np.diag(covariance(jac, res, method=m, blocks=3)))
            hits[m].append(np.abs(err) <= 2 * se)
    cover = {m: float(np.mean(h)) for m, h in hits.items()}
    assert cover["gauss-newton"] < 0.6, cover
    assert cover["gauss-newton"] < cover["hac"] < 0.75, cover
    assert 0.84 <= cover["ar1"] <= 0.99, cover


def test_sandwiches_equal_gauss_newton_for_independent_residuals():
    """On independent residuals of one variance both sandwiches come close to s² H⁻¹, and the
    default bandwidth and ρ stay small."""
    from fitting.covariance import ar1_correlation
    from fitting.covariance import hac_bandwidth

    rng = np.random.default_rng(3)
    jac, res = rng.normal(size=(3 * 400, 2)), rng.normal(size=3 * 400)
    gn = covariance(jac, res, method="gauss-newton")
    hac = covariance(jac, res, method="hac", blocks=3)
    np.testing.assert_allclose(np.diag(hac), np.diag(gn), rtol=0.3)
    np.testing.assert_allclose(np.diag(covariance(jac, res, method="ar1", blocks=3)), np.diag(gn), rtol=0.3)
    assert ar1_correlation(res, 3) < 0.1
    scores = (jac * res[:, None]).reshape(3, 400, 2).sum(0)
    assert hac_bandwidth(scores) <= 4


def test_unknown_method_and_bad_blocks_are_refused():
    import pytest

    jac, res = np.ones((6, 1)), np.ones(6)
    with pytest.raises(ValueError, match="unknown covariance method"):
        covariance(jac, res, method="bootstrap")
    with pytest.raises(ValueError, match="blocks"):
        covariance(jac, res, method="hac", blocks=4)
