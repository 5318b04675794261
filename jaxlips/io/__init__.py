"""Reading and writing model files (imported on first use: reading a model imports jax)."""

from jaxlips.lazy_exports import lazy_exports

_LAZY = {"NiftySimModel": "niftysim", "read_niftysim": "niftysim", "write_displacements": "niftysim"}


__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
