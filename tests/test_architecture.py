"""The architecture's contracts: layers import downwards only (library -> baselines -> training
-> CLI), and the step path a core runs is named.

Why a test: the environment library (``formation_env/``) is what users build on; if it
imported the baselines, the training recipe or the CLI, a change there could break an env,
and an install without the training extra could fail to import it. Each folder's imports
are read from the source (every ``import`` statement, also those inside functions).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from tests.reference_core import ReferenceCore

ROOT = Path(__file__).resolve().parents[1]
#: folder -> the installed package it maps to
LAYERS = {
    "formation_env": "formation_env",
    "baselines": "formation_env.baselines",
    "training": "formation_env.training",
    "cli": "formation_env.cli",
}
#: which layers each layer may import (besides itself)
ALLOWED = {
    "formation_env": set(),
    "baselines": {"formation_env"},
    "training": {"formation_env", "baselines"},
    "cli": {"formation_env", "baselines", "training"},
}
#: the one upward edge: ``python -m formation_env`` runs the CLI
ENTRY_POINTS = {ROOT / "formation_env" / "__main__.py"}


def _layer_of(module: str) -> str | None:
    """The layer an absolute module name belongs to (None outside the project)."""
    best = None
    for folder, package in LAYERS.items():
        if module == package or module.startswith(package + "."):
            if best is None or len(package) > len(LAYERS[best]):
                best = folder
    return best


def _imported_modules(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def _violations(folder: str) -> list[str]:
    out = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        if path in ENTRY_POINTS:
            continue
        for module in _imported_modules(path):
            layer = _layer_of(module)
            if layer is not None and layer != folder and layer not in ALLOWED[folder]:
                out.append(f"{path.relative_to(ROOT)} imports {module}")
    return sorted(set(out))


@pytest.mark.parametrize("folder", sorted(LAYERS))
def test_layer_imports_only_the_layers_below(folder: str) -> None:
    assert _violations(folder) == []


def test_the_check_sees_an_upward_import(tmp_path: Path) -> None:
    """The reader must catch a function-local upward import (the check can fail)."""
    source = "def f():\n    from formation_env.training.ppo import Args\n    return Args\n"
    probe = tmp_path / "probe.py"
    probe.write_text(source)
    assert "formation_env.training.ppo" in _imported_modules(probe)
    assert _layer_of("formation_env.training.ppo") == "training"
    assert _layer_of("formation_env.cli.commands._io") == "cli"
    assert _layer_of("formation_env.core.sim") == "formation_env"


def test_the_step_path_is_named() -> None:
    """Which implementation a core steps with is explicit (and in its repr)."""
    from formation_env.config import TaskConfig
    from formation_env.core import FormationCore

    shared = FormationCore(TaskConfig(n_robots=3), 1)
    reference = ReferenceCore(TaskConfig(n_robots=3), 1)
    assert shared.step_path == "fused" and "step_path='fused'" in repr(shared)
    assert reference.step_path == "reference"


def test_no_two_library_modules_share_a_file_name() -> None:
    """Two ``kernels.py`` with different jobs make every mention of "kernels.py" ambiguous;
    each module's file name says what it holds, once in the package."""
    names = [p.name for p in (ROOT / "formation_env").rglob("*.py") if p.name != "__init__.py"]
    assert sorted({n for n in names if names.count(n) > 1}) == []


def test_building_a_task_config_does_not_load_numba() -> None:
    """The config takes its defaults from `formation_env.limits`, not from the compiled
    dynamics: building a config must not cost numba's import (about 40 MB, 0.2 s)."""
    code = (
        "import sys; from formation_env.config import TaskConfig; TaskConfig(); "
        "assert 'numba' not in sys.modules, 'numba was imported'"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
