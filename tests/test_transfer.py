"""The transfer protocol (``formation-env transfer``): a tiny run, and bad input refused."""

from __future__ import annotations

import importlib.util
import json
import os

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

from formation_env.cli import main

needs_sb3 = pytest.mark.skipif(
    importlib.util.find_spec("stable_baselines3") is None, reason="needs the train extra"
)


def _one_line(capsys, rc, *needles):
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and len(err) == 1, err
    assert "Traceback" not in err[0]
    for n in needles:
        assert n in err[0], err[0]


@needs_sb3
def test_a_learned_policy_and_the_reference_on_the_same_seeds(tmp_path, capsys):
    out = tmp_path / "t"
    rc = main(["transfer", "--policy", "ppo:training/checkpoints/star6_v2.zip", "--sizes", "3",
               "6", "--episodes", "2", "--seed", "5", "--out", str(out)])  # fmt: skip
    assert rc == 0
    doc = json.loads((out / "transfer.json").read_text())
    assert doc["seeds"] == [5, 6] and doc["sizes"] == [3, 6]
    assert [(r["n_robots"], r["policy"]) for r in doc["rows"]] == [
        (3, "reference"), (3, "ppo:star6_v2"), (6, "reference"), (6, "ppo:star6_v2"),
    ]  # fmt: skip
    for r in doc["rows"]:
        assert r["episodes"] == 2 and 0.0 <= r["success_rate"] <= 1.0
    assert (out / "transfer.png").read_bytes()[:4] == b"\x89PNG"
    assert "| N | policy | success |" in (out / "transfer.md").read_text()
    printed = capsys.readouterr().out
    assert "ppo:star6_v2" in printed and "reference" in printed
    # the same folder again is refused without --force
    rc = main(["transfer", "--sizes", "3", "--episodes", "1", "--out", str(out)])
    _one_line(capsys, rc, "--force")


@pytest.mark.parametrize(
    ("sizes", "needle"),
    [
        (["3", "x"], "must be integers, got 'x'"),
        (["0"], "1 … 1024, got 0"),
        (["-4"], "got -4"),
        (["2000"], "got 2000"),
        (["6", "6"], "gives 6 twice"),
        (["2.5"], "must be integers"),
    ],
)
def test_bad_sizes_are_refused_in_one_line(tmp_path, capsys, sizes, needle):
    rc = main(["transfer", "--sizes", *sizes, "--out", str(tmp_path / "o")])
    _one_line(capsys, rc, "--sizes", needle)
    assert not (tmp_path / "o").exists()


def test_a_size_the_task_cannot_hold_is_refused_before_any_rollout(tmp_path, capsys):
    # the ellipse's perimeter holds no 1000-robot chain at d_des
    rc = main(["transfer", "--task", "Ellipse5Chain-v2", "--sizes", "5", "1000", "--out",
               str(tmp_path / "o")])  # fmt: skip
    _one_line(capsys, rc, "1000 robots")


def test_bad_options_are_refused_in_one_line(tmp_path, capsys):
    rc = main(["transfer", "--task", "Nope-v9", "--out", str(tmp_path / "o")])
    _one_line(capsys, rc, "Nope-v9")
    rc = main(["transfer", "--episodes", "0", "--out", str(tmp_path / "o")])
    _one_line(capsys, rc, "--episodes")
    rc = main(["transfer", "--policy", "nonsense", "--out", str(tmp_path / "o")])
    _one_line(capsys, rc, "nonsense")
