"""jaxlips: a differentiable, physically-based simulator of sticky lips.

Units are SI throughout: metres, kilograms, seconds, pascals (so forces in newtons, densities in
kg/m³, damping in 1/s). Node order of hexahedra is VTK_HEXAHEDRON.

Public API:
- :mod:`jaxlips.tled`: the TLED solver (``make_model``, ``simulate``, ``internal_force``, …).
- :mod:`jaxlips.materials`: the neo-Hookean law. :mod:`jaxlips.loads`: NiftySim load curves.
- :mod:`jaxlips.io`: NiftySim XML models.

Importing jaxlips turns off one XLA CPU fusion (``--xla_cpu_experimental_ynn_fusion_type=-reduce``)
unless ``XLA_FLAGS`` already sets that option: in jax 0.10 the YNNPACK reduce fusion returns wrong
float32 results for multiply-then-reduce over a middle axis on large arrays (measured here: errors of
order 1 at 25,600 elements). It only takes effect if jaxlips is imported before JAX starts its CPU
backend; the solver's kernels avoid that pattern either way.
"""

import os as _os

_YNN_FLAG = "--xla_cpu_experimental_ynn_fusion_type=-reduce"
if "xla_cpu_experimental_ynn_fusion_type" not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (_os.environ.get("XLA_FLAGS", "") + " " + _YNN_FLAG).strip()

from .errors import JaxlipsError as JaxlipsError  # noqa: E402
from .errors import MeshError as MeshError  # noqa: E402
from .errors import ModelFileError as ModelFileError  # noqa: E402
from .errors import SimulationError as SimulationError  # noqa: E402
from .errors import UnstableTimeStepError as UnstableTimeStepError  # noqa: E402

# The solver's names are imported on first use (PEP 562), so that ``jaxlips --help`` and the
# subcommands' parsers do not import jax (seconds); ``from jaxlips import simulate`` works as before.
from .lazy_exports import lazy_exports  # noqa: E402

_LAZY = {
    "LoadShape": "loads",
    "NeoHookean": "materials",
    "BoundaryConditions": "tled",
    "TLEDModel": "tled",
    "Trajectory": "tled",
    "critical_time_step": "tled",
    "internal_force": "tled",
    "lumped_mass": "tled",
    "make_model": "tled",
    "simulate": "tled",
}


__getattr__, __dir__ = lazy_exports(__name__, _LAZY)


__version__ = "0.1.0"
