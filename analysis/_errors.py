"""Errors of the analysis package: bad input a user can act on (printed on one line by the CLI)."""


class AnalysisError(Exception):
    """Bad input or a failed analysis; the message says what is wrong and what to do."""
