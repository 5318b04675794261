"""Fitting where the lips stick: the glue profile g(x) along the mouth line, and its report.

``jaxlips fit … --glue-profile N`` (:func:`fitting.orchestrate.fit_clip` with ``glue_profile=N``)
fits the profile's N log-space coefficients (:class:`~jaxlips.lips.glue_profile.GlueProfile`) next
to the glue strength (the profile's mean over the glued part), the evaporation rate and the
nuisances, with the count of openings in the residual (:data:`~fitting.problem.COUNT_WEIGHT`: for a
double opening, two and then one at the merge, the signal of where the lips stick) and the
profile's prior rows (roughness ω = :data:`~jaxlips.lips.glue_profile.PROFILE_SMOOTHNESS`, and the
gauge mean(c) = 0).

:func:`profile_report` is what ``params.json`` holds under ``"glue_profile"``: g(x) on a grid of
:data:`~jaxlips.lips.glue_profile.PROFILE_GRID` points from −1 to 1 with its standard error (delta
method through g(x) = G·p(x; c), from the fit's covariance of log G and c), the coefficients and
their covariance.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxlips.lips.glue_profile import PROFILE_GRID, profile_basis

from .covariance import covariance
from .problem import FitProblem, unknowns

__all__ = ["profile_report"]


def profile_report(problem: FitProblem, result, *, points: int = PROFILE_GRID) -> dict:
    """The fitted profile for ``params.json``: ``x``, ``g``, ``g_stderr`` on ``points`` (≥ 41) from
    −1 to 1, ``coefficients``, ``covariance`` of (log glue strength, coefficients), the settings."""
    profile = problem.scene.glue_profile
    if profile is None or "glue_profile" not in problem.names or "glue_strength" not in problem.names:
        raise ValueError("a profile report needs a fit of glue_strength and glue_profile")
    x = np.linspace(-1.0, 1.0, int(points))
    n = int(profile.coefficients.shape[0])
    basis = jnp.asarray(profile_basis(x, n, span=profile.span, symmetric=profile.symmetric), profile.basis.dtype)
    y = unknowns(problem, result.values)
    flat, unravel = ravel_pytree(y)
    names = list(result.names)
    cols = [names.index("glue_strength")] + [names.index(f"glue_profile[{k}]") for k in range(n)]

    def g_of(theta):
        yy = unravel(theta)
        moved = eqx.tree_at(lambda p: p.coefficients, profile, yy.glue_profile)
        return jnp.exp(yy.glue_strength) * moved.relative(basis)

    g, grad = jax.jit(lambda th: (g_of(th), jax.jacfwd(g_of)(th)))(flat)  # one program, not many small ones
    g, grad = np.asarray(g, np.float64), np.asarray(grad, np.float64)  # (points,), (points, P)
    cov = covariance(np.asarray(result.jacobian), np.asarray(result.residuals), method=result.stderr_method,
                     blocks=problem.num_blocks, penalty_rows=problem.num_penalty_rows)
    var = np.einsum("ip,pq,iq->i", grad, cov, grad)
    sub = cov[np.ix_(cols, cols)]
    return {
        "x": x.tolist(),
        "g": g.tolist(),
        "g_stderr": np.sqrt(np.maximum(var, 0.0)).tolist(),
        "coefficients": [result.values[f"glue_profile[{k}]"] for k in range(n)],
        "covariance": sub.tolist(),
        "covariance_of": ["log glue_strength"] + [f"glue_profile[{k}]" for k in range(n)],
        "span": list(profile.span),
        "symmetric": bool(profile.symmetric),
        "smoothness": problem.profile_smoothness,
        "count_weight": problem.count_weight,
    }
