"""pyproject.toml installs without setuptools' deprecation warnings: an SPDX licence, and a package list that
names every folder whose files are installed."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).parents[1]
INSTALLED = ("*.py", "*.msg", "*.json", "py.typed")


def test_every_installed_folder_is_a_listed_package() -> None:
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    packages, mapping = set(setuptools["packages"]), setuptools["package-dir"]
    missing = []
    for package, folder in mapping.items():
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_dir() and "__pycache__" not in path.parts and any(
                    next(path.glob(pattern), None) for pattern in INSTALLED):
                name = ".".join([package, *path.relative_to(ROOT / folder).parts])
                if name not in packages and name not in mapping:
                    missing.append(name)
    assert not missing, f"folders with installed files that pyproject.toml's packages do not list: {missing}"


def test_the_licence_is_an_spdx_expression() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert isinstance(project["license"], str)  # a table is deprecated by setuptools >= 77
    assert "license-files" in project
