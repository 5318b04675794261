"""Errors of the fitting package (printed on one line by the CLI)."""

from jaxlips.errors import JaxlipsError


class FitError(JaxlipsError):
    """Bad input to a fit, or a fit that failed (diverged, produced NaN, found no opening)."""
