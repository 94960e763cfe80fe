"""Bad input to the command line and its checkpoint loading: refused before any work.

Each test names one defect that was found by attacking the CLI: the input used to run the
wrong job, run minutes before failing, or end in a traceback. Every refusal is one line on
stderr with exit code 2 that names the problem and the numbers; the work itself is
replaced by a stub that fails the test if it is reached.
"""

from __future__ import annotations

import importlib.util
import io
import json
import sys
import types
from pathlib import Path

import pytest
from checkpoint_files import rewrite_zip

from formation_env.cli import main

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "training" / "checkpoints" / "star6.zip"


needs_sb3 = pytest.mark.skipif(
    importlib.util.find_spec("stable_baselines3") is None, reason="needs the train extra"
)


def _no_work(*args: object, **kwargs: object) -> None:
    raise AssertionError("the work started before the options were checked")


def _one_line_error(capsys: pytest.CaptureFixture[str], rc: int, *needles: str) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and ": note: " not in ln]
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def no_evaluation(monkeypatch: pytest.MonkeyPatch) -> None:
    """``evaluate`` with its rollouts replaced by :func:`_no_work`."""
    import importlib

    harness = importlib.import_module("formation_env.baselines.evaluate")
    monkeypatch.setattr(harness, "compare", _no_work)


def _evaluate(tmp_path: Path, *flags: str) -> int:
    return main(["evaluate", "--out", str(tmp_path / "out"), "--no-figures", *flags])


def _garbage_weights(members: dict[str, bytes]) -> None:
    members["policy.pth"] = b"not a tensor file " * 8


def _nan_weights(members: dict[str, bytes]) -> None:
    import torch

    state = torch.load(io.BytesIO(members["policy.pth"]), weights_only=True)
    state["action_net.weight"][0, 0] = float("nan")
    buf = io.BytesIO()
    torch.save(state, buf)
    members["policy.pth"] = buf.getvalue()


def _declares_30_dims(members: dict[str, bytes]) -> None:
    """Metadata (and statistics) of 30-dim observations over weights of 27 inputs."""
    data = json.loads(members["data"])
    data["observation_space"]["_shape"] = [30]
    members["data"] = json.dumps(data).encode()
    extras = json.loads(members["formation_env.json"])
    rms = extras["vecnormalize"]["obs_rms"]
    rms["mean"], rms["var"] = rms["mean"] + [0.0] * 3, rms["var"] + [1.0] * 3
    members["formation_env.json"] = json.dumps(extras).encode()


# ------------------------------------------------------------------ evaluate --shape
@pytest.mark.parametrize(
    ("task", "label", "why"),
    [("switch_v1", "Switch-v1", "schedule"), ("RandomShape-v1", "RandomShape-v1", "random shape")],
)
def test_evaluate_refuses_shape_on_a_task_that_picks_its_own_targets(
    task, label, why, tmp_path, no_evaluation, capsys
):
    """``--shape heart`` on switch_v1 ran the ellipse schedule, labelled ``shape=heart``."""
    rc = _evaluate(tmp_path, "--task", task, "--shape", "heart", "--episodes", "1")
    _one_line_error(capsys, rc, "--shape", label, why)


# ------------------------------------------------------------------ corrupted weights
@needs_sb3
@pytest.mark.parametrize(
    ("edit", "problem"),
    [
        (_garbage_weights, "'policy.pth' is not a readable weights file"),
        (_nan_weights, "NaN or infinite"),
    ],
    ids=["garbage", "nan"],
)
def test_corrupted_weights_in_a_valid_zip_are_one_line(
    edit, problem, tmp_path, monkeypatch, no_evaluation, capsys
):
    """A readable zip with a bad ``policy.pth`` passed the preflight, then a traceback."""
    import formation_env.training.ppo

    path = rewrite_zip(SHIPPED, tmp_path / "bad.zip", edit)
    rc = _evaluate(tmp_path, "--policy", f"ppo:{path}", "--episodes", "1")
    _one_line_error(capsys, rc, "bad.zip", problem)
    monkeypatch.setattr(formation_env.training.ppo, "train", _no_work)
    rc = main(["train", "--resume", str(path), "--timesteps", str(10**8), "--out", str(tmp_path)])
    _one_line_error(capsys, rc, "bad.zip", problem)


@needs_sb3
def test_weights_of_another_observation_size_than_the_metadata(tmp_path, no_evaluation, capsys):
    """Metadata of 30-dim observations over 27-input weights loaded, then failed at the first
    step with a broadcast error that named no file."""
    path = rewrite_zip(SHIPPED, tmp_path / "obs30.zip", _declares_30_dims)
    rc = _evaluate(tmp_path, "--policy", f"ppo:{path}", "--episodes", "1")
    _one_line_error(capsys, rc, "obs30.zip", "27 inputs", "30-dim")


@needs_sb3
def test_resume_with_no_steps_left_is_refused(tmp_path, monkeypatch, capsys):
    """``--timesteps`` at or below the checkpoint's count trained nothing and said success."""
    import formation_env.training.ppo

    monkeypatch.setattr(formation_env.training.ppo, "train", _no_work)
    rc = main(["train", "--resume", str(SHIPPED), "--timesteps", "64", "--out", str(tmp_path)])
    _one_line_error(capsys, rc, "--timesteps 64", "6008832")


# ------------------------------------------------------------------ render --size
@pytest.mark.parametrize(
    ("flags", "needle"),
    [
        (["--size", "100000"], "--size must be 16 to 4096"),
        (["--size", "20000"], "--size must be 16 to 4096"),
        (["--size", "4096", "--steps", "1000000", "--frame-skip", "1"], "GiB"),
    ],
    ids=["size-1e5", "size-2e4", "frames"],
)
def test_render_bounds_the_frames(flags, needle, tmp_path, monkeypatch, capsys):
    """``--size 100000`` ended in a pygame traceback, 20000 in a MemoryError after 74 s."""
    from formation_env.cli.commands import render

    monkeypatch.setattr(render, "render_episode", _no_work)
    rc = main(["render", "--out", str(tmp_path / "a.gif"), *flags])
    _one_line_error(capsys, rc, needle)


# ------------------------------------------------------------------ bench --plot
@pytest.mark.parametrize(
    ("plot", "needle"),
    [("afile/scaling.png", "is a file"), ("scaling.xyz", ".png"), ("scaling", "extension")],
    ids=["under-a-file", "format", "no-extension"],
)
def test_bench_checks_the_plot_before_the_benchmark(plot, needle, tmp_path, monkeypatch, capsys):
    """An unusable ``--plot`` was only refused after the 16-27 s benchmark."""
    fake = types.ModuleType("benchmarks.bench_envs")
    fake.run_from_args = _no_work  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "benchmarks.bench_envs", fake)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("")
    rc = main(["bench", "--quick", "--plot", plot])
    _one_line_error(capsys, rc, "--plot", needle)


# ------------------------------------------------------------------ evaluate sizes
@pytest.mark.parametrize(
    ("flags", "needle"),
    [
        (["--episodes", str(10**9)], "1000000000 episodes"),
        (["--max-cycles", str(10**9), "--episodes", "1"], "1000000001 steps"),
    ],
    ids=["episodes", "max-cycles"],
)
def test_evaluate_bounds_the_recordings(flags, needle, tmp_path, no_evaluation, capsys):
    """``--episodes 10**9`` printed ``error: MemoryError`` after allocating."""
    rc = _evaluate(tmp_path, *flags)
    _one_line_error(capsys, rc, "GiB", needle)


# ------------------------------------------------------------------ empty and repeated names
@pytest.mark.parametrize(
    ("flags", "needle"),
    [
        (["--task", ""], "--task"),
        (["--task", "star6,,ellipse5"], "--task"),
        (["--policy", ","], "--policy"),
        (["--policy", ""], "--policy"),
        (["--policy", "ppo:"], "needs a checkpoint path"),
    ],
    ids=["task-empty", "task-gap", "policy-comma", "policy-empty", "ppo-no-path"],
)
def test_evaluate_refuses_empty_names(flags, needle, tmp_path, no_evaluation, capsys):
    """``--task ""`` and ``--policy ,`` ran the defaults (star6, analytic)."""
    rc = _evaluate(tmp_path, *flags, "--episodes", "1")
    _one_line_error(capsys, rc, needle)


def test_evaluate_refuses_two_names_of_one_results_row(tmp_path, no_evaluation, capsys):
    """Results are keyed by label: two checkpoints named final.zip in two runs, a task given by
    name and id, or a policy and its alias ran twice and kept only the last row."""
    runs = []
    for run in ("a", "b"):
        (tmp_path / run).mkdir()
        runs.append(tmp_path / run / "final.zip")
        runs[-1].write_bytes(SHIPPED.read_bytes())
    cases = [
        (["--policy", f"ppo:{runs[0]}", "--policy", f"ppo:{runs[1]}"], "ppo:final"),
        (["--task", "star6,Star6-v0"], "'star6'"),
        (["--policy", "analytic,paper"], "'analytic'"),
    ]
    for flags, row in cases:
        rc = _evaluate(tmp_path, *flags, "--episodes", "1")
        _one_line_error(capsys, rc, "results row", row)
