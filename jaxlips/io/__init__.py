"""Reading and writing model files (imported on first use: reading a model imports jax)."""

_LAZY = {"NiftySimModel": "niftysim", "read_niftysim": "niftysim", "write_displacements": "niftysim"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
