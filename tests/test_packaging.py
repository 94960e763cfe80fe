"""Packaging conventions: version, licence, typing marker, the module's public names."""

from __future__ import annotations

from importlib import metadata
from pathlib import Path

import pytest

import formation_env

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

ROOT = Path(__file__).resolve().parents[1]


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def test_version_comes_from_the_installed_metadata():
    try:
        installed = metadata.version("formation-env")
    except metadata.PackageNotFoundError:  # pragma: no cover - a tree that is not installed
        pytest.skip("formation-env is not installed")
    assert formation_env.__version__ == installed
    written = _pyproject()["project"]["version"]  # the one place the version is written
    init = (ROOT / "formation_env" / "__init__.py").read_text(encoding="utf-8")
    assert f'"{written}"' not in init


def test_licence_is_an_spdx_string_with_its_file():
    project = _pyproject()["project"]
    assert project["license"] == "MIT"
    assert project["license-files"] == ["LICENSE"]
    assert "MIT License" in (ROOT / "LICENSE").read_text(encoding="utf-8")


def test_py_typed_is_shipped():
    assert (ROOT / "formation_env" / "py.typed").is_file()
    assert "py.typed" in _pyproject()["tool"]["setuptools"]["package-data"]["formation_env"]


def test_dir_lists_the_lazily_loaded_names():
    names = dir(formation_env)
    for name in ("env", "parallel_env", "raw_env", "formation_v0", "shapes", "__version__"):
        assert name in names
    assert set(formation_env.__all__) <= set(names)


def test_extras_use_pygame_ce():
    extras = _pyproject()["project"]["optional-dependencies"]
    for extra in ("render", "dev"):
        names = [req.split(">")[0].split("=")[0].strip() for req in extras[extra]]
        assert "pygame-ce" in names and "pygame" not in names
