"""Fitting the saliva parameters (glue strength, evaporation rate) to a video's opening curves.

Public API::

    Target.from_curves(curves)            the video's curves (from analysis.extract / read_csv)
    make_problem(scene, mesh, target, names=(...)) -> FitProblem
    fit(problem, start=None) -> FitResult (values, stderr, correlation, convergence, curves)
    residuals(theta, problem), jacobian(problem, theta), simulated_curves(problem, theta)
    FitError
"""

import sys as _sys
import types as _types

from ._errors import FitError as FitError

# Imported on first use (PEP 562): ``fitting.cli`` builds the ``jaxlips fit`` parser without jax.
from jaxlips.lazy_exports import lazy_exports

_LAZY = {
    "covariance": "fit",
    "fit": "fit",
    "PARAMETERS": "objective",
    "FitProblem": "objective",
    "from_theta": "objective",
    "jacobian": "objective",
    "make_problem": "objective",
    "residuals": "objective",
    "simulated_curves": "objective",
    "to_theta": "objective",
    "FitResult": "result",
    "Target": "target",
}


__getattr__, __dir__ = lazy_exports(__name__, _LAZY)


class _Package(_types.ModuleType):
    """Keeps ``fitting.fit`` the function: importing the submodule ``fitting.fit`` would otherwise
    bind the module over it (the eager ``from .fit import fit`` used to rebind it afterwards)."""

    def __setattr__(self, name, value):
        if name == "fit" and isinstance(value, _types.ModuleType):
            return
        super().__setattr__(name, value)


_sys.modules[__name__].__class__ = _Package
