"""Standard errors of the fitted parameters: Gauss–Newton, and robust to residuals correlated in time.

Two estimates of the covariance of the unknowns θ from the Jacobian J (M × P) and the residuals r
(M,) at the end of a fit, with H = JᵀJ:

* ``"gauss-newton"``: s² H⁻¹, s² = Σr²/(M − P). Right when the residuals are independent with one
  variance. A fit's residuals are not: what is left over from the render, the OpenCV measurement and
  the frame sampling is a smooth misfit that runs over many frames, so s² H⁻¹ counts every frame as
  new evidence and its error bars are several times too small (the demo's glue strength came back
  4.8 SE off).
* ``"ar1"``: the sandwich H⁻¹ Jᵀ Σ J H⁻¹ with the residuals' covariance Σ = C ⊗ R(ρ)
  modelled: each metric's residuals an AR(1) process in time with one lag-1 correlation ρ (pooled
  over the metrics, with the small-sample correction ρ + (1 + 3ρ)/T of a correlation estimated from
  fitted residuals), R_ij = ρ^|i−j|, and C the metrics' covariance at one frame (3 × 3,
  divided by T − P). With ρ = 0 and C diagonal and equal this is s² H⁻¹.
* ``"hac"`` (the default): the nonparametric Newey & West (1987) sandwich H⁻¹ S H⁻¹: per-frame scores
  g_t = Σ_k J_{k,t}ᵀ r_{k,t} (P,), S = Γ₀ + Σ_{l=1}^{L} (1 − l/(L+1)) (Γ_l + Γ_lᵀ),
  Γ_l = Σ_t g_t g_{t+l}ᵀ, with Andrews' (1991) AR(1) plug-in bandwidth L = 1.1447 (α̂ T)^{1/3}, scaled
  by T/(T − P).

Which one: on regressions with AR(1) residuals of known truth (``tests/fitting/test_covariance.py``,
ρ = 0.85, 40 frames × 3 metrics) ±2 SE covered the truth 44 % of the time with ``"gauss-newton"``,
60 % with ``"hac"`` (the Bartlett kernel truncates a long correlation: the known small-sample
failure of HAC) and 86 % with ``"ar1"``. On the fits of 40 synthetic clips through the whole
render → OpenCV → fit chain (``benchmarks/coverage_study.py``) the residuals are not an AR(1)
process (lag-1 correlations −0.5 to 0.8, a few large misfits where a column breaks a frame early or
late) and ``"hac"`` covered most often: glue strength 75 %, evaporation rate 62 % (``"ar1"`` 62 % /
55 %, ``"gauss-newton"`` 50 % / 45 %), so it is the default. None of them reaches the 95 % it claims
alone: most of each clip's error is a systematic misfit of the measured curves that the fit absorbs
into the parameters and that no estimate from the residuals' size and correlation can see. That part
is estimated by rendering the fitted mouth and measuring it again (:mod:`fitting.systematic`, added
by ``standard_errors(..., systematic=)``; ``jaxlips fit`` does it by default): with it ``"hac"``
covered 90 % and 85 %.

Both go through the singular values of J: a direction the residuals do not depend on (a singular value
at the round-off level of the largest) has infinite variance, so a parameter the data do not
determine gets an infinite standard error, not the zero a pseudo-inverse would give it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["METHODS", "DEFAULT_METHOD", "covariance", "hac_bandwidth", "ar1_correlation", "standard_errors"]

#: the covariance estimates (see the module doc)
METHODS = ("hac", "ar1", "gauss-newton")
DEFAULT_METHOD = "hac"


def _inverse_parts(jac: np.ndarray):
    """H⁻¹ on the determined subspace, and the parameters touched by an undetermined direction."""
    m, p = jac.shape
    _, sv, vt = np.linalg.svd(jac, full_matrices=False)
    tol = (sv.max() if sv.size else 0.0) * max(m, p) * np.finfo(np.float64).eps
    det = sv > tol
    h_inv = (vt[det].T / sv[det] ** 2) @ vt[det]
    touched = (np.abs(vt[~det]) > 1e-6).any(axis=0) if (~det).any() else np.zeros(p, bool)
    return h_inv, touched


def hac_bandwidth(scores: np.ndarray) -> int:
    """Andrews' AR(1) plug-in bandwidth for the Bartlett kernel from the (T, P) scores."""
    t = scores.shape[0]
    x, y = scores[:-1], scores[1:]
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.sum(x * y, axis=0) / np.sum(x * x, axis=0)
    rho = np.clip(np.nan_to_num(rho), -0.97, 0.97)
    sigma2 = np.var(y - rho * x, axis=0) + 1e-300
    num = np.sum(4 * rho**2 * sigma2**2 / ((1 - rho) ** 6 * (1 + rho) ** 2))
    den = np.sum(sigma2**2 / (1 - rho) ** 4)
    alpha = num / den if den > 0 else 0.0
    return int(np.clip(np.floor(1.1447 * (alpha * t) ** (1 / 3)), 1, max(t - 1, 1)))


def ar1_correlation(res: np.ndarray, blocks: int) -> float:
    """The pooled lag-1 correlation ρ of the (K·T,) residuals, small-sample corrected, in [0, 0.98]."""
    r = np.asarray(res, dtype=np.float64).reshape(blocks, -1)
    t = r.shape[1]
    den = float(np.sum(r[:, :-1] ** 2))
    rho = float(np.sum(r[:, 1:] * r[:, :-1])) / den if den > 0 else 0.0
    rho = min(max(rho, 0.0), 0.98)
    return float(min(rho + (1.0 + 3.0 * rho) / t, 0.98))


def covariance(jac: np.ndarray, res: np.ndarray, *, method: str = DEFAULT_METHOD, blocks: int = 1,
               bandwidth: int | None = None, penalty_rows: int = 0) -> np.ndarray:
    """Covariance (P, P) of the unknowns by ``method`` (see the module doc).

    ``blocks``: the number K of metric blocks the M residuals are made of (M = K·T, metric-major);
    ``"ar1"`` and ``"hac"`` correlate their frames. ``bandwidth``: L for ``"hac"`` (default: Andrews'
    rule). ``penalty_rows``: the last rows are a penalty (the activation's smoothness), not data: they
    enter the curvature H = JᵀJ (a prior that holds the knots), not the scatter of the data's scores
    nor s².
    """
    if method not in METHODS:
        raise ValueError(f"unknown covariance method {method!r}: use one of {', '.join(METHODS)}")
    jac = np.asarray(jac, dtype=np.float64)
    res = np.asarray(res, dtype=np.float64)
    h_inv, touched = _inverse_parts(jac)
    if penalty_rows:
        jac, res = jac[:-penalty_rows], res[:-penalty_rows]
    m, p = jac.shape
    if method != "gauss-newton" and m % blocks:
        raise ValueError(f"{m} residuals do not split into {blocks} blocks of frames")
    if method == "gauss-newton":
        cov = float(np.sum(res**2)) / max(m - p, 1) * h_inv
    elif method == "ar1":
        t = m // blocks
        rho = ar1_correlation(res, blocks)
        r = res.reshape(blocks, t)
        c = r @ r.T / max(t - p, 1)
        lag = np.arange(t)
        sigma = np.kron(c, rho ** np.abs(lag[:, None] - lag[None]))
        cov = h_inv @ (jac.T @ sigma @ jac) @ h_inv
    else:
        t = m // blocks
        scores = (jac * res[:, None]).reshape(blocks, t, p).sum(axis=0)  # (T, P)
        lag = hac_bandwidth(scores) if bandwidth is None else int(bandwidth)
        s = scores.T @ scores
        for l in range(1, min(lag, t - 1) + 1):
            gamma = scores[:-l].T @ scores[l:]
            s += (1.0 - l / (lag + 1.0)) * (gamma + gamma.T)
        cov = t / max(t - p, 1) * h_inv @ s @ h_inv
    # a parameter with a share of an undetermined direction: infinite variance, undefined correlations
    if touched.any():
        cov[touched, :] = np.nan
        cov[:, touched] = np.nan
        cov[touched, touched] = np.inf
    return cov


def standard_errors(jac: np.ndarray, res: np.ndarray, names, values: dict[str, float], positive, *,
                    method: str = DEFAULT_METHOD, blocks: int = 1, penalty_rows: int = 0,
                    systematic: np.ndarray | None = None) -> tuple[dict, np.ndarray]:
    """Standard errors of the natural values (delta method: value · SE(log value) for the positive
    ones) and the correlation matrix, from the Jacobian w.r.t. the unknowns (in ``names`` order);
    ``method``, ``blocks``, ``penalty_rows``: :func:`covariance`. ``systematic``: a (P, P) covariance
    of the measurement's systematic error in the unknowns, added to the residuals' one
    (:func:`fitting.systematic.systematic_covariance`)."""
    cov = covariance(jac, res, method=method, blocks=blocks, penalty_rows=penalty_rows)
    if systematic is not None:
        cov = cov + np.asarray(systematic, np.float64)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    stderr = {n: float(values[n] * se[i] if positive(n) else se[i]) for i, n in enumerate(names)}
    return stderr, corr
