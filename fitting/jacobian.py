"""The residuals' forward-mode Jacobian, streamed: memory flat in the number of time steps.

:func:`residuals_and_jacobian` builds the whole Jacobian by forward-mode ``jvp`` along each unknown
at once, so that only the small (3T × P) Jacobian is kept rather than every linearisation point of the
time loop (reverse mode's tape); the fit's solver is handed it (:func:`fitting.solver.least_squares`
with ``jacobian=``, through :func:`fitting.solver.given_residuals`). The P tangents go through the simulation batched
(``vmap``): measured faster than one after the other on every mouth mesh
(``benchmarks/bench_fit.py --tangents``: coarse mouth vmap over 4 tangents 6.2× a forward run,
paper mouth over 3 tangents 4.57× against 26.7× with ``lax.map``). A single tangent is a plain JVP.
The unknowns are a pytree (:class:`~jaxlips.lips.parameters.LipParameters`); the Jacobian's columns
follow its flattening (:func:`jax.flatten_util.ravel_pytree`), the order of ``problem.names``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree
from jaxtyping import Array

from jaxlips.lips.parameters import LipParameters

from .problem import FitProblem, residuals

__all__ = ["jacobian", "residuals_and_jacobian"]


@jax.jit
def residuals_and_jacobian(problem: FitProblem, y: LipParameters) -> tuple[Array, Array]:
    """Residuals (3T,) and their Jacobian (3T, P) w.r.t. the flattened unknowns, by forward mode.
    Compiled as one program per problem structure, the one the fit runs (so a check of the Jacobian
    and a fit of the same problem compile it once)."""
    flat, unravel = ravel_pytree(y)
    basis = jnp.eye(flat.shape[0], dtype=flat.dtype)
    push = lambda v: jax.jvp(lambda f: residuals(unravel(f), problem), (flat,), (v,))  # noqa: E731
    if flat.shape[0] == 1:
        # one tangent: a plain JVP. vmap over a batch of one is 7x slower on XLA CPU (coarse mouth,
        # float32, 30 frames: 17.5 s against 2.4 s for the plain JVP and 1.0 s for the residuals alone)
        ys, jac_t = push(basis[0])
        return ys, jac_t[:, None]
    ys, jac_t = jax.vmap(push)(basis)
    return ys[0], jac_t.T


def jacobian(problem: FitProblem, y: LipParameters) -> Array:
    """(3T, P) Jacobian of the residuals w.r.t. the unknowns, by forward mode
    (:func:`residuals_and_jacobian`'s program)."""
    return residuals_and_jacobian(problem, y)[1]
