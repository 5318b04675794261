"""Fitting the saliva parameters (glue strength, evaporation rate) to a video's opening curves.

The path, video curves → problem → fit::

    from analysis import extract
    import fitting, jaxlips
    target = fitting.Target.from_curves(extract("clip.mp4"))
    scene = fitting.fit_scene("single", jaxlips.mouth_mesh("coarse"), fps=60)
    problem = fitting.make_problem(scene, target, ("glue_strength", "evaporation_rate", "onset", "muscle_gain"))
    result = fitting.fit(problem)          # FitResult: values, stderr, correlation, convergence, curves

Modules: :mod:`~fitting.target` (the video's curves), :mod:`~fitting.measurement` (what the
analysis would measure of a simulation), :mod:`~fitting.problem` (unknowns, residuals),
:mod:`~fitting.jacobian` (streamed forward-mode Jacobian), :mod:`~fitting.solver`
(Levenberg–Marquardt), :mod:`~fitting.search` (start search), :mod:`~fitting.covariance`,
:mod:`~fitting.orchestrate` (:func:`fit`), :mod:`~fitting.result`, :mod:`~fitting.synthetic` (a
rendered mouth with known parameters) and :mod:`~fitting.plots`. The unknowns are a
:class:`jaxlips.LipParameters` pytree; every parameter keeps its name from the command line to the
residual.
"""

import sys as _sys
import types as _types

from jaxlips.lazy_exports import lazy_exports

from .errors import FitError as FitError

# Imported on first use (PEP 562): the ``jaxlips fit`` parser is built without jax.
_LAZY = {
    "fit": "orchestrate",
    "covariance": "covariance",
    "FitProblem": "problem",
    "fit_scene": "problem",
    "make_problem": "problem",
    "residuals": "problem",
    "simulated_curves": "problem",
    "unknowns": "problem",
    "values_of": "problem",
    "fitted_scene": "problem",
    "start_values": "problem",
    "jacobian": "jacobian",
    "FitResult": "result",
    "Target": "target",
    "soft_curves": "measurement",
    "synthetic_video": "synthetic",
}


__getattr__, __dir__ = lazy_exports(__name__, _LAZY)


class _Package(_types.ModuleType):
    """Keeps ``fitting.jacobian`` and ``fitting.covariance`` the functions: importing the submodule of
    the same name (``fitting.orchestrate`` does) would otherwise bind the module over the package's
    name, and ``from fitting import jacobian`` would give the module or the function depending on
    what was imported before. ``from fitting.jacobian import ...`` is unaffected."""

    def __setattr__(self, name, value):
        if name in _LAZY and isinstance(value, _types.ModuleType):
            return
        super().__setattr__(name, value)


_sys.modules[__name__].__class__ = _Package
