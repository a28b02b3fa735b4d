"""The plan of the house: brdf <- {fitting, scenes} <- studies <- cli, nothing importing
upwards, and only public names crossing packages."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("brdf", "export", "fitting", "scenes", "studies", "cli")
ALLOWED = {
    "brdf": set(),
    "export": {"brdf"},
    "fitting": {"brdf"},
    "scenes": {"brdf", "export"},
    "studies": {"brdf", "export", "fitting", "scenes"},
    "cli": {"brdf", "export", "fitting", "scenes", "studies"},
}


def imports(path: Path) -> list[str]:
    """Absolute module names imported anywhere in the file (function bodies included)."""
    names = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.append(node.module)
    return names


def modules(package: str) -> list[Path]:
    return sorted((ROOT / package).glob("*.py"))


@pytest.mark.parametrize("package", [p for p in PACKAGES if (ROOT / p).is_dir()])
def test_packages_import_only_the_layers_below(package):
    for path in modules(package):
        for name in imports(path):
            top = name.split(".")[0]
            if top in PACKAGES and top != package:
                assert top in ALLOWED[package], f"{path.relative_to(ROOT)} imports {name}"


@pytest.mark.parametrize("package", [p for p in PACKAGES if (ROOT / p).is_dir()])
def test_only_public_modules_cross_packages(package):
    for path in modules(package):
        for name in imports(path):
            parts = name.split(".")
            if parts[0] in PACKAGES and parts[0] != package:
                private = [p for p in parts[1:] if p.startswith("_")]
                assert not private, f"{path.relative_to(ROOT)} imports private {name}"
