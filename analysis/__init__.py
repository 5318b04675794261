"""Video analysis: the reference paper's mouth-opening metrics from any video (work in progress)."""

from ._errors import AnalysisError as AnalysisError
