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
    except metadata.PackageNotFoundError:  # a tree that is not installed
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


def _package_folders() -> set[str]:
    """Installed package names of every folder with an ``__init__.py`` under the mapped roots."""
    roots = {"formation_env": "formation_env", "baselines": "formation_env.baselines"}
    roots["training"] = "formation_env.training"
    roots["cli"] = "formation_env.cli"
    names = set()
    for folder, package in roots.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            names.add(".".join((package, *rel)))
    return names


def test_every_package_folder_is_installed_under_formation_env():
    setuptools = _pyproject()["tool"]["setuptools"]
    data_only = {"formation_env.training.checkpoints"}  # the shipped PPO checkpoints
    assert set(setuptools["packages"]) == _package_folders() | data_only
    assert setuptools["package-dir"] == {
        "formation_env.baselines": "baselines",
        "formation_env.training": "training",
        "formation_env.cli": "cli",
    }


def test_a_directory_with_its_own_training_and_baselines_changes_nothing(tmp_path):
    """Users' own ``training/`` and ``baselines/`` folders neither shadow ours nor break them."""
    import importlib.util
    import subprocess
    import sys

    for name in ("training", "baselines"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(
            f"raise ImportError('the user folder {name}/ was imported')\n", encoding="utf-8"
        )
        (tmp_path / name / "policy.py").write_text("", encoding="utf-8")
    code = """
import importlib.util, pathlib
import formation_env.baselines, formation_env.training
from formation_env.baselines import AnalyticPolicy, make_env, resolve_task
from formation_env.baselines.specs import load_policy_spec
for module in (formation_env.baselines, formation_env.training):
    assert not pathlib.Path(module.__file__).resolve().is_relative_to(pathlib.Path.cwd()), module
env = make_env(resolve_task("ellipse5")[1])
obs, _ = env.reset(seed=0)
assert AnalyticPolicy(env).act(obs).keys() == obs.keys()
if importlib.util.find_spec("stable_baselines3") is not None:  # the [train] extra
    ckpt = pathlib.Path(formation_env.training.__file__).parent / "checkpoints" / "ellipse5.zip"
    if ckpt.is_file():
        assert load_policy_spec(f"ppo:{ckpt}", env).act(obs).keys() == obs.keys()
        print("ppo loaded")
print("ok")
"""
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().endswith("ok")
    if importlib.util.find_spec("stable_baselines3") is not None:
        assert "ppo loaded" in done.stdout  # the shipped checkpoint, as the PPO policy
