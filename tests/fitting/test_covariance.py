"""The Gauss–Newton covariance: (JᵀJ)⁻¹ s² where the data determine the parameters, infinite where not."""

from __future__ import annotations

import numpy as np

from fitting.covariance import covariance, standard_errors


def test_matches_the_normal_equations_when_determined():
    rng = np.random.default_rng(0)
    jac, res = rng.normal(size=(40, 3)), 0.1 * rng.normal(size=40)
    ref = np.sum(res**2) / (40 - 3) * np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(covariance(jac, res), ref, rtol=1e-10, atol=1e-16)


def test_an_undetermined_parameter_has_an_infinite_error_not_zero():
    """A parameter the residuals do not depend on (its Jacobian column is zero, e.g. a saliva
    parameter in a window where the lips never stick): a pseudo-inverse reports SE 0, which reads
    as "known exactly"; the truth is "not determined at all"."""
    rng = np.random.default_rng(1)
    jac, res = rng.normal(size=(40, 3)), 0.1 * rng.normal(size=40)
    jac[:, 1] = 0.0
    se, corr = standard_errors(jac, res, ("a", "b", "c"), {"a": 1.0, "b": 2.0, "c": 3.0}, lambda n: False)
    assert se["b"] == np.inf
    ref = np.sum(res**2) / (40 - 3) * np.linalg.inv(jac[:, [0, 2]].T @ jac[:, [0, 2]])
    np.testing.assert_allclose([se["a"], se["c"]], np.sqrt(np.diag(ref)), rtol=1e-10)
    assert np.isnan(corr[1]).all() and np.isfinite(corr[np.ix_([0, 2], [0, 2])]).all()
