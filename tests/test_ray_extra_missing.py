"""The Ray options without Ray: one line naming the extra, exit code 2 (main suite)."""

from __future__ import annotations

import importlib.util

import pytest

from formation_env.cli import main

_HAS_RAY = importlib.util.find_spec("ray") is not None


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    return err


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--policy", "zero", "--task", "ellipse5", "--episodes", "1", "--workers", "2"],
        ["basin", "--shape", "star", "--starts", "4", "--address", "auto"],
    ],
)
def test_ray_options_need_the_ray_backend(capsys, tmp_path, argv):
    err = _one_line_error(capsys, [*argv, "--out", str(tmp_path)])
    assert "need --backend ray" in err


@pytest.mark.skipif(_HAS_RAY, reason="Ray is installed here")
@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--policy", "zero", "--task", "ellipse5", "--episodes", "1"],
        ["basin", "--shape", "star", "--starts", "4"],
    ],
)
def test_ray_backend_without_ray_names_the_extra(capsys, tmp_path, argv):
    err = _one_line_error(capsys, [*argv, "--backend", "ray", "--out", str(tmp_path)])
    assert 'pip install -e ".[rllib]"' in err


def test_train_flags_of_the_other_recipe_are_refused(capsys, tmp_path):
    out = ["--out", str(tmp_path)]
    err = _one_line_error(capsys, ["train", "--backend", "rllib", "--num-swarms", "8", *out])
    assert "--num-swarms is a flag of the SB3 recipe" in err
    err = _one_line_error(capsys, ["train", "--num-env-runners", "2", *out])
    assert "--num-env-runners is a flag of --backend rllib" in err


@pytest.mark.skipif(_HAS_RAY, reason="Ray is installed here")
def test_train_rllib_without_ray_names_the_extra(capsys, tmp_path):
    err = _one_line_error(capsys, ["train", "--backend", "rllib", "--out", str(tmp_path)])
    assert 'pip install -e ".[rllib]"' in err
    assert not any(tmp_path.iterdir())  # refused before the run folder exists


@pytest.mark.skipif(_HAS_RAY, reason="Ray is installed here")
def test_rllib_policy_without_ray_names_the_extra(capsys, tmp_path):
    argv = ["evaluate", "--policy", f"rllib:{tmp_path}", "--episodes", "1", "--out", str(tmp_path)]
    assert 'pip install -e ".[rllib]"' in _one_line_error(capsys, argv)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--env-layout", "grouped"], "--env-layout must be one of ['slots', 'multi_agent']"),
        (["--torch-threads", "0"], "--torch-threads must be an integer >= 1, got 0"),
        (["--num-envs-per-runner", "0"], "--num-envs-per-runner must be an integer >= 1"),
        (
            ["--train-batch-size", "1000", "--minibatch-size", "2000"],
            "--minibatch-size (2000) must not exceed --train-batch-size (1000)",
        ),
    ],
)
def test_bad_rllib_recipe_flags_are_one_line(capsys, tmp_path, flags, message):
    """Refused before Ray starts (with or without Ray installed), before any folder."""
    err = _one_line_error(
        capsys,
        ["train", "--backend", "rllib", "--task", "Star6-v2", *flags, "--out", str(tmp_path)],
    )
    assert message in err
    assert not any(tmp_path.iterdir())
