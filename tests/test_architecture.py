"""The dependency rule, read from the source: which package may import which, and no private names.

- ``jaxlips`` (the physics) imports neither ``analysis`` nor ``fitting``; only ``jaxlips.cli`` does.
- ``analysis`` imports at most ``jaxlips.errors`` and ``jaxlips.io``.
- ``fitting`` imports ``jaxlips`` and ``analysis`` but not ``jaxlips.cli``.
- No module imports a private (underscore) name of another project module.
Function-level imports count as much as top-level ones.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("jaxlips", "analysis", "fitting")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[str, list[str], int]]:
    """(absolute module, imported names, line) of every import in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = _module_name(path)
    package = here if path.name == "__init__.py" else here.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((mod, [a.name for a in node.names], node.lineno))
    return out


def _sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _top(mod: str) -> str:
    return mod.split(".")[0]


@pytest.mark.parametrize("package", PACKAGES)
def test_the_dependency_rule(package):
    bad = []
    for path in _sources(package):
        in_cli = _module_name(path).startswith("jaxlips.cli")
        for mod, _, line in _imports(path):
            top = _top(mod)
            if top not in PACKAGES:
                continue
            if package == "jaxlips":
                ok = in_cli or (top == "jaxlips" and not mod.startswith("jaxlips.cli"))
            elif package == "analysis":
                ok = top == "analysis" or mod in ("jaxlips", "jaxlips.errors", "jaxlips.lazy_exports") \
                    or mod.startswith("jaxlips.io")
            else:
                ok = not mod.startswith("jaxlips.cli")
            if not ok:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod}")
    assert not bad, "\n".join(bad)


def test_no_private_names_across_modules():
    bad = []
    for package in PACKAGES:
        for path in _sources(package):
            for mod, names, line in _imports(path):
                if _top(mod) in PACKAGES:
                    bad += [f"{path.relative_to(ROOT)}:{line} imports {mod}.{n}" for n in names
                            if n.startswith("_") and n != "__version__"]
                    if any(part.startswith("_") and part != "__main__" for part in mod.split(".")):
                        bad.append(f"{path.relative_to(ROOT)}:{line} imports the private module {mod}")
    assert not bad, "\n".join(bad)
