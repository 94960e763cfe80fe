"""``formation-env bench --compare REV``: the harness, on a tiny stand-in package.

Why a stand-in: a real comparison compiles every numba kernel once per side (~40 s each
on a 2-core machine). The machinery under test (git archive, fresh processes alternating,
per-side caches, ratios, "n/a", one-line errors, a clean checkout) does not depend on
what the package computes, so the tests build a temporary git repository whose
``formation_env`` is a few lines of numpy, and point ``--tree`` at it. That the real cases
run on this tree's API is checked in-process, on the kernels the test session has loaded.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
from pathlib import Path

import pytest

from benchmarks.bench_compare import CASES, _time_case, format_compare
from benchmarks.bench_envs import format_table
from formation_env.cli import main

REPO = Path(__file__).resolve().parents[1]

#: the stand-in's committed ``formation_env``: a PettingZoo-like env of numpy work, no
#: ``task`` argument (so ``parallel_moving_v1`` is "n/a" at HEAD)
_FAKE = """
import numpy as np


class _Env:
    def __init__(self, n_robots=6):
        self.possible_agents = [f"robot_{i}" for i in range(n_robots)]
        self.agents = []
        self._x = np.linspace(0.0, 1.0, 4000)

    def reset(self, seed=None):
        self.agents = list(self.possible_agents)

    def step(self, actions):
        for _ in range(4):
            self._x = np.sin(self._x) + 0.5


def parallel_env(shape="star", n_robots=6, max_cycles=100):
    return _Env(n_robots)
"""
#: the working tree's uncommitted change: the ``task`` argument exists on "ours" only
_FAKE_WITH_TASK = _FAKE.replace(
    'def parallel_env(shape="star", n_robots=6, max_cycles=100):',
    'def parallel_env(shape="star", n_robots=6, max_cycles=100, task=None):',
)
_FAST = ["--cases", "parallel_star6,parallel_moving_v1,vector_v0", "--steps-scale", "0.25"]


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@example.org", "-C", str(repo), *args],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip


@pytest.fixture
def fake_repo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A git repository whose HEAD holds the stand-in, its working tree a change to it."""
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))
    repo = tmp_path / "repo"
    (repo / "formation_env").mkdir(parents=True)
    init = repo / "formation_env" / "__init__.py"
    init.write_text(_FAKE)
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "commit", "-q", "-m", "stand-in")
    init.write_text(_FAKE_WITH_TASK)
    return repo


def _one_line(capsys: pytest.CaptureFixture[str], rc: int, needle: str) -> None:
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert needle in err, err


def test_compare_head_gives_ratios_near_one_and_na_and_a_clean_checkout(
    fake_repo: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = _git(fake_repo, "status", "--porcelain")
    ours_status = _git(REPO, "status", "--porcelain")
    out = tmp_path / "res" / "compare.json"
    argv = ["bench", "--compare", "HEAD", "--quick", "--json", "--tree", str(fake_repo)]
    assert main([*argv, *_FAST, "--out", str(out)]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res == json.loads(out.read_text())
    assert not [p.name for p in out.parent.iterdir() if p.name != "compare.json"]
    assert res["rounds"] == 3 and res["commit"] == _git(fake_repo, "rev-parse", "HEAD").strip()
    assert res["ours"]["uncommitted_changes"] is True
    rows = {r["name"]: r for r in res["cases"]}
    star = rows["parallel_star6"]
    assert all(math.isfinite(v) and v > 0 for v in star["ratios"]) and len(star["ratios"]) == 3
    # the same code on both sides: the ratio is 1 up to this machine's noise
    assert 0.5 < star["ratio"] < 2.0, star
    assert star["ratio_min"] <= star["ratio"] <= star["ratio_max"]
    # parallel_env(task=...) exists in the working tree only: n/a, with the reason
    moving = rows["parallel_moving_v1"]
    assert moving["ratio"] is None and moving["ours_rate"] > 0 and moving["theirs_rate"] is None
    assert "TypeError" in moving["theirs_error"] and moving["ours_error"] is None
    assert rows["vector_v0"]["ratio"] is None  # no gymnasium ids in the stand-in
    table = format_compare(res)
    assert "n/a" in table and max(len(line) for line in table.splitlines()) <= 100
    # git archive into a temporary folder: neither checkout changed
    assert _git(fake_repo, "status", "--porcelain") == status
    assert _git(REPO, "status", "--porcelain") == ours_status


def test_compare_table_without_json(fake_repo: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "--compare", "HEAD", "--rounds", "2", "--tree", str(fake_repo)]
    assert main([*argv, "--cases", "parallel_star6", "--steps-scale", "0.1"]) == 0
    table = capsys.readouterr().out
    assert "2 rounds" in table and "PettingZoo N=6 star" in table


@pytest.mark.parametrize("rev", ["no-such-revision", "HEAD~5", "--all"])
def test_a_bad_revision_is_one_line_with_exit_code_2(
    rev: str, fake_repo: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = _git(fake_repo, "status", "--porcelain")
    _one_line(capsys, main(["bench", f"--compare={rev}", "--tree", str(fake_repo)]), rev)
    assert _git(fake_repo, "status", "--porcelain") == status


def test_not_a_git_checkout_is_one_line_with_exit_code_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))
    plain = tmp_path / "plain"
    plain.mkdir()
    _one_line(capsys, main(["bench", "--compare", "HEAD", "--tree", str(plain)]), "git checkout")


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--rounds", "3"], "--compare"),
        (["--compare", "HEAD", "--plot", "s.png"], "--plot"),
        (["--compare", "HEAD", "--rounds", "0"], "--rounds"),
        (["--compare", "HEAD", "--cases", "bogus"], "bogus"),
    ],
    ids=["rounds-alone", "plot", "zero-rounds", "unknown-case"],
)
def test_bad_flags_are_one_line(
    argv: list[str], needle: str, fake_repo: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _one_line(capsys, main(["bench", *argv, "--tree", str(fake_repo)]), needle)


@pytest.mark.filterwarnings("ignore:.*out of date:DeprecationWarning")  # v0 and v1 on purpose
def test_the_cases_run_on_this_trees_api() -> None:
    """Every case builds and steps on this tree (small B: the API, not the speed)."""
    for case in CASES:
        small = dataclasses.replace(case, num_envs=min(case.num_envs, 4))
        got = _time_case(small, 0.01)
        assert "error" not in got, (case.name, got)
        assert got["process_s"] > 0 and got["wall_s"] > 0


def test_the_bench_table_shows_the_v1_cases_within_100_columns() -> None:
    res = {
        "notes": ["mpe2 not installed: case 1 has no peer (pip install mpe2)"],
        "parallel6": {"ours": 10_000.0},
        "vector": [{"B": 4096, "N": 5, "ours": 3e6, "threads": {"ours": 2}}],
        "vector_v1": {"B": 4096, "N": 5, "task": "formation_v1", "v0": 3e6, "v1": 2e6},
        "parallel_v1": {"Star6-v1": 5_000.0, "Moving-v1": 2_500.0, "RandomShape-v1": 4_000.0},
        "scaling": [{"N": 10, "vector_s": 1e-4, "parallel_s": 5e-5}],
        "scaling_threads": 2,
        "ratio_10k_1k": 5.3,
        "rss_mb_10k": 195.0,
        "rss_mb_import": 38.0,
        "ip": {10_000: 3.3e7, 100_000: 3.1e7},
        "machine": {
            "cpus": 2, "numba_threads": 2, "python": "3.11.7", "numpy": "2.4.6",
            "numba": "0.68.1", "torch": "2.13.0+cpu", "vmas": None, "mpe2": None,
            "load_avg_1min": 1.5,
        },
    }  # fmt: skip
    table = format_table(res)
    assert max(len(line) for line in table.splitlines()) <= 100, table
    assert "1.50x v0 at B=4096 N=5" in table  # the v1 cost over the v0 one
    assert "2.00x v0 N=6 star" in table  # Star6-v1 over the v0 PettingZoo env
    assert "2.00x Star6-v1" in table and "1.25x Star6-v1" in table
