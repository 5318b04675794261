"""Errors of the analysis package: bad input a user can act on (printed on one line by the CLI)."""

from jaxlips.errors import JaxlipsError

__all__ = ["AnalysisError"]


class AnalysisError(JaxlipsError):
    """Bad input or a failed analysis; the message says what is wrong and what to do."""
