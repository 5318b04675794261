"""Fitting the saliva parameters (glue strength, evaporation rate) to a video's opening curves.

Public API::

    Target.from_curves(curves)            the video's curves (from analysis.extract / read_csv)
    make_problem(scene, mesh, target, names=(...)) -> FitProblem
    fit(problem, start=None) -> FitResult (values, stderr, correlation, convergence, curves)
    residuals(theta, problem), jacobian(problem, theta), simulated_curves(problem, theta)
    FitError
"""

from ._errors import FitError as FitError
from .fit import covariance as covariance
from .fit import fit as fit
from .objective import PARAMETERS as PARAMETERS
from .objective import FitProblem as FitProblem
from .objective import from_theta as from_theta
from .objective import jacobian as jacobian
from .objective import make_problem as make_problem
from .objective import residuals as residuals
from .objective import simulated_curves as simulated_curves
from .objective import to_theta as to_theta
from .result import FitResult as FitResult
from .target import Target as Target
