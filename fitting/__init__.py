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
:mod:`~fitting.identifiability` (what the clip did not determine, in words),
:mod:`~fitting.window` (the first opening of a clip), :mod:`~fitting.orchestrate` (:func:`fit` of a
problem, :func:`fit_clip` of a clip end to end), :mod:`~fitting.corpus` (:func:`fit_many`: a corpus
on Dask), :mod:`~fitting.result`, :mod:`~fitting.synthetic` (a rendered mouth with known
parameters) and :mod:`~fitting.plots`. The unknowns are a
:class:`jaxlips.LipParameters` pytree; every parameter keeps its name from the command line to the
residual. :mod:`~fitting.clip` fits a whole clip (an activation over time); :mod:`~fitting.profile`
reports a fitted glue profile along the mouth line.
"""

from jaxlips.lazy_exports import lazy_exports

from .errors import FitError as FitError

# Imported on first use (PEP 562): the ``jaxlips fit`` parser is built without jax. No name here is
# also a submodule's (importing the submodule would bind it over the name): the Jacobian and the
# covariance are ``fitting.jacobian.jacobian`` and ``fitting.covariance.covariance``.
_LAZY = {
    "fit": "orchestrate",
    "fit_clip": "orchestrate",
    "fit_many": "corpus",
    "FitProblem": "problem",
    "fit_scene": "problem",
    "make_problem": "problem",
    "residuals": "problem",
    "simulated_curves": "problem",
    "unknowns": "problem",
    "values_of": "problem",
    "fitted_scene": "problem",
    "start_values": "problem",
    "FitResult": "result",
    "Target": "target",
    "soft_curves": "measurement",
    "synthetic_video": "synthetic",
    "profile_report": "profile",
}


__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

