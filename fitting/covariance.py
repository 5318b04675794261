"""Standard errors of the fitted parameters from the Gauss–Newton covariance."""

from __future__ import annotations

import numpy as np

__all__ = ["covariance", "standard_errors"]


def covariance(jac: np.ndarray, res: np.ndarray) -> np.ndarray:
    """Gauss–Newton covariance s² (JᵀJ)⁺ of the parameters, s² = Σr²/(M − P)."""
    m, p = jac.shape
    dof = max(m - p, 1)
    s2 = float(np.sum(res**2)) / dof
    return s2 * np.linalg.pinv(jac.T @ jac)




def standard_errors(jac: np.ndarray, res: np.ndarray, names, values: dict[str, float], positive) -> tuple[dict, np.ndarray]:
    """Standard errors of the natural values (delta method: value · SE(log value) for the positive
    ones) and the correlation matrix, from the Jacobian w.r.t. the unknowns (in ``names`` order)."""
    cov = covariance(jac, res)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    stderr = {n: float(values[n] * se[i] if positive(n) else se[i]) for i, n in enumerate(names)}
    return stderr, corr
