"""``evaluate --backend ray`` and ``basin --backend ray`` say when a run is too small to pay.

The note is one line on stderr, the exit code stays 0, and the local backend prints none.
Which sizes get it is tested without Ray (``tests/test_ray_breakeven.py``); these runs are
tiny, so they get it.

Runs in the rllib extra's environment: ``python -m pytest -m ray``.
"""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")

from formation_env.cli import main  # noqa: E402


@pytest.fixture(scope="module")
def fresh_ray():
    """No Ray running: the commands start their own (and it is shut down afterwards)."""
    if ray.is_initialized():
        ray.shutdown()
    yield
    ray.shutdown()


def _notes(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("note: ")]


def test_small_ray_evaluation_gets_one_note(fresh_ray, tmp_path, capsys):
    argv = ["evaluate", "--policy", "reference", "--task", "Ellipse5-v2", "--episodes", "2",
            "--max-cycles", "20", "--no-figures", "--out"]  # fmt: skip
    assert main([*argv, str(tmp_path / "ray"), "--backend", "ray", "--workers", "2"]) == 0
    (note,) = _notes(capsys.readouterr().err)
    assert note.startswith("note: 2 seeds x 20 steps = 40 episode-steps")
    assert note.endswith("the local backend is likely faster")
    assert main([*argv, str(tmp_path / "local")]) == 0
    assert _notes(capsys.readouterr().err) == []


def test_small_ray_basin_gets_one_note(fresh_ray, capsys):
    argv = ["basin", "--shape", "star", "--starts", "16", "--t-max", "1", "--no-figure"]
    assert main([*argv, "--backend", "ray", "--workers", "2"]) == 0
    (note,) = _notes(capsys.readouterr().err)
    assert note.startswith("note: 16 starts x 20 steps = 320 start-steps")
    assert main(argv) == 0
    assert _notes(capsys.readouterr().err) == []
