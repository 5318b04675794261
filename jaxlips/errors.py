"""Errors a user can act on. The CLI prints their message on one line, without a traceback."""

from __future__ import annotations

__all__ = ["JaxlipsError", "MeshError", "ModelFileError", "UnstableTimeStepError", "SimulationError", "OutputError"]


class JaxlipsError(Exception):
    """Base class of every error raised for bad input or a failed run."""


class ModelFileError(JaxlipsError, ValueError):
    """A model file (e.g. NiftySim XML) is malformed or uses an unsupported feature."""


class MeshError(JaxlipsError, ValueError):
    """The mesh is unusable: an inverted element, bad connectivity, …"""


class UnstableTimeStepError(JaxlipsError, ValueError):
    """The explicit time step exceeds the estimated critical time step."""


class SimulationError(JaxlipsError, RuntimeError):
    """A run produced NaN/inf or otherwise failed."""


class OutputError(JaxlipsError, OSError):
    """An output file or folder cannot be written; the message names the user's path."""
