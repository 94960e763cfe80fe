"""The package's Gymnasium ids in worker processes that never imported the package.

Gymnasium >= 1.0 loads no plugin entry points, so a fresh interpreter knows an id only once
the module that registers it is imported. The two standard routes are tested under
``spawn`` (a fresh interpreter per worker, the default on macOS and Windows):

- the ``module:id`` form, ``"formation_env:formation_env/Ellipse5-v0"``, which makes
  Gymnasium import the package inside the worker;
- the plain id from a script that imports ``formation_env`` at its top: ``spawn`` and
  ``forkserver`` workers import the main script before they unpickle the env factory.

(Ray workers get the ids through the package's worker setup hook, tested with Ray.)
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

_ROOT = Path(__file__).resolve().parents[1]


def _step_twice(env_id: str, start_method: str) -> None:
    import gymnasium
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([functools.partial(gymnasium.make, env_id)] * 2, start_method=start_method)
    try:
        obs = venv.reset()
        assert obs.shape[0] == 2 and np.all(np.isfinite(obs))
        obs, _, _, _ = venv.step(np.zeros((2, *venv.action_space.shape), dtype=np.float32))
        assert np.all(np.isfinite(obs))
    finally:
        venv.close()


def test_module_form_id_in_spawn_workers():
    _step_twice("formation_env:formation_env/Ellipse5-v0", "spawn")


def test_plain_id_in_spawn_workers_of_a_script(tmp_path):
    script = tmp_path / "train_script.py"
    script.write_text(
        textwrap.dedent(
            f"""
            import formation_env  # registers the ids; spawn workers import this script first
            import sys
            sys.path.insert(0, {str(Path(__file__).parent)!r})
            from test_worker_ids import _step_twice

            if __name__ == "__main__":
                _step_twice("formation_env/Ellipse5-v0", sys.argv[1])
            """
        )
    )
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(_ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    for method in ("spawn", "forkserver"):
        proc = subprocess.run(
            [sys.executable, str(script), method],
            capture_output=True,
            text=True,
            env=env,
            cwd=tmp_path,
            timeout=600,
        )
        assert proc.returncode == 0, (method, proc.stderr[-2000:])
