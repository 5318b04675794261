"""Standard errors of the fitted parameters from the Gauss–Newton covariance."""

from __future__ import annotations

import numpy as np

__all__ = ["covariance", "standard_errors"]


def covariance(jac: np.ndarray, res: np.ndarray) -> np.ndarray:
    """Gauss–Newton covariance s² (JᵀJ)⁻¹ of the parameters, s² = Σr²/(M − P).

    By the singular values of J: a direction the residuals do not depend on (a singular value at
    the round-off level of the largest) has infinite variance, so a parameter the data do not
    determine gets an infinite standard error, not the zero a pseudo-inverse would give it.
    """
    jac = np.asarray(jac, dtype=np.float64)
    m, p = jac.shape
    dof = max(m - p, 1)
    s2 = float(np.sum(np.asarray(res, dtype=np.float64) ** 2)) / dof
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    tol = (sv.max() if sv.size else 0.0) * max(m, p) * np.finfo(np.float64).eps
    det = sv > tol
    cov = (vt[det].T / sv[det] ** 2) @ vt[det]
    # a parameter with a share of an undetermined direction: infinite variance, undefined correlations
    touched = (np.abs(vt[~det]) > 1e-6).any(axis=0) if (~det).any() else np.zeros(p, bool)
    if touched.any():
        cov[touched, :] = np.nan
        cov[:, touched] = np.nan
        cov[touched, touched] = np.inf
    return s2 * cov



def standard_errors(jac: np.ndarray, res: np.ndarray, names, values: dict[str, float], positive) -> tuple[dict, np.ndarray]:
    """Standard errors of the natural values (delta method: value · SE(log value) for the positive
    ones) and the correlation matrix, from the Jacobian w.r.t. the unknowns (in ``names`` order)."""
    cov = covariance(jac, res)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    stderr = {n: float(values[n] * se[i] if positive(n) else se[i]) for i, n in enumerate(names)}
    return stderr, corr
