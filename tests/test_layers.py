"""The import graph keeps its layers: lower layers never import upper ones (ARCHITECTURE.md).

Every ``import`` and ``from … import`` in the package is read with :mod:`ast` (imports inside
functions included, since lazy imports are still dependencies), resolved to a module name, and
checked against the layer rules below.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: the bottom layer: process settings, errors, shape checks, the config record
BASE = ("ninet._version", "ninet.errors", "ninet.shapes", "ninet.config", "ninet.runtime")

#: package (or module) → the only ninet modules it may import (prefixes)
ALLOWED = {
    "ninet._version": (),
    "ninet.errors": (),
    "ninet.shapes": ("ninet.errors",),
    "ninet.config": ("ninet.errors",),
    "ninet.runtime": ("ninet.errors",),
    "ninet.geometry": ("ninet.geometry",) + BASE,  # Intrinsics and the disparity/depth/normal maths
    "ninet.disparity_normals": BASE,  # the disparity-space normals of a map (§5), beside geometry
    "ninet.io": ("ninet.io", "ninet.geometry") + BASE,  # calibration readers return geometry.Intrinsics
    "ninet.models": ("ninet.models", "ninet.disparity_normals") + BASE,
}

#: package → ninet modules it must never import (prefixes)
FORBIDDEN = {
    "ninet.predict": ("ninet.train", "ninet.eval", "ninet.ablate", "ninet.bench", "ninet.demo"),
    "ninet.eval": ("ninet.train", "ninet.ablate", "ninet.bench", "ninet.demo"),
    "ninet.data": ("ninet.train", "ninet.predict", "ninet.eval", "ninet.ablate", "ninet.bench", "ninet.demo"),
    "ninet.viz": ("ninet.train", "ninet.predict", "ninet.eval", "ninet.ablate", "ninet.bench", "ninet.demo"),
    "ninet": ("ninet_cli",),
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(path: Path, source: str | None = None) -> set[str]:
    """Every ninet module ``path`` imports, as absolute dotted names (``from a import b`` yields ``a`` and ``a.b``)."""
    tree = ast.parse(path.read_text() if source is None else source, filename=str(path))
    package = module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            submodules = [alias.name for alias in node.names if _is_module(f"{stem}.{alias.name}")]
            if len(submodules) < len(node.names):  # some names are attributes of ``stem`` itself
                found.add(stem)
            found.update(f"{stem}.{alias.name}" for alias in node.names)
    return {name for name in found if name == "ninet" or name.startswith(("ninet.", "ninet_cli"))}


def _is_module(name: str) -> bool:
    path = ROOT.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _within(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _owner(module: str, table: dict) -> str | None:
    """The most specific key of ``table`` that ``module`` belongs to."""
    keys = [key for key in table if _within(module, key)]
    return max(keys, key=len) if keys else None


def violations() -> list[str]:
    problems = []
    for path in sorted((ROOT / "ninet").rglob("*.py")):
        module = module_name(path)
        imports = imported_modules(path)
        owner = _owner(module, ALLOWED)
        if owner is not None:
            for name in imports:
                # ``from ninet.errors import DataError`` also yields ``ninet.errors.DataError``: judge its module
                if not any(_within(name, allowed) for allowed in ALLOWED[owner]):
                    problems.append(f"{module} imports {name} (above {owner})")
        for key in [k for k in FORBIDDEN if _within(module, k)]:
            problems += [f"{module} imports {name}" for name in imports if any(_within(name, f) for f in FORBIDDEN[key])]
    return sorted(set(problems))


def test_layers_hold():
    assert violations() == []


def test_package_root_is_not_imported_below():
    """Modules below the package root read the version from ``ninet._version``, not ``ninet``."""
    offenders = [
        module_name(p)
        for p in sorted((ROOT / "ninet").rglob("*.py"))
        if p.name != "__init__.py" or p.parent != ROOT / "ninet"
        if "ninet" in imported_modules(p) and module_name(p) != "ninet"
    ]
    assert offenders == []


# -- the checker itself, on files it must judge ---------------------------------------------------


@pytest.mark.parametrize(
    "source, where, expected",
    [
        ("from ninet.train.trainer import Trainer\n", "ninet/models/x.py", {"ninet.train.trainer", "ninet.train.trainer.Trainer"}),
        ("def f():\n    import ninet.eval.sums\n", "ninet/io/x.py", {"ninet.eval.sums"}),
        ("from . import blocks\n", "ninet/models/x.py", {"ninet.models.blocks"}),
        ("from ..errors import DataError\n", "ninet/io/x.py", {"ninet.errors", "ninet.errors.DataError"}),
        ("from ninet import io, __version__\n", "ninet/data/x.py", {"ninet", "ninet.io", "ninet.__version__"}),
        ("from ninet import io\n", "ninet/data/x.py", {"ninet.io"}),
        ("import numpy as np\n", "ninet/io/x.py", set()),
    ],
)
def test_imported_modules_resolves(source, where, expected):
    assert imported_modules(ROOT / where, source) == expected


def test_checker_flags_an_upward_import(monkeypatch, tmp_path):
    (tmp_path / "ninet" / "train").mkdir(parents=True)
    (tmp_path / "ninet" / "train" / "losses.py").write_text("")
    """A models/ file importing train/ is reported (the checker can fail)."""
    fake_root = tmp_path
    (fake_root / "ninet" / "models").mkdir()
    (fake_root / "ninet" / "models" / "bad.py").write_text("from ninet.train.losses import NINetLoss\n")
    (fake_root / "ninet" / "models" / "good.py").write_text("from ninet.models.blocks import conv\nfrom ninet.errors import ShapeError\n")
    monkeypatch.setitem(globals(), "ROOT", fake_root)
    assert violations() == [
        "ninet.models.bad imports ninet.train.losses (above ninet.models)",
        "ninet.models.bad imports ninet.train.losses.NINetLoss (above ninet.models)",
    ]
