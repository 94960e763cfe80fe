"""The TorchRL PPO recipe ``examples/torchrl_ppo.py``: a tiny run trains, evaluates and writes
its files.

Why a test: the recipe runs on the BenchMARL venv's TorchRL (0.11), which nothing else in the
suite imports, so this is what keeps the documented command working. Marked ``benchmarl`` and
deselected by default: run it in the BenchMARL venv with
``python -m pytest -q -m benchmarl tests/test_torchrl_ppo.py``; without TorchRL it skips.
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
from pathlib import Path
from types import ModuleType

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

pytest.importorskip("benchmarl")  # the venv whose TorchRL the recipe is written against
pytest.importorskip("torchrl")
torch = pytest.importorskip("torch")
numba = pytest.importorskip("numba")

from tests.example_scripts import load_example  # noqa: E402

pytestmark = [
    pytest.mark.benchmarl,
    pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested:UserWarning"),
    pytest.mark.filterwarnings("ignore::DeprecationWarning"),
]

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "examples" / "torchrl_ppo.py"


def _recipe() -> ModuleType:
    """The example script as a module."""
    return load_example("torchrl_ppo")


@pytest.mark.slow
def test_the_tiny_run_trains_evaluates_and_writes_its_files(tmp_path, monkeypatch):
    recipe = _recipe()
    monkeypatch.chdir(tmp_path)  # anything written relative to the working directory lands here
    threads = torch.get_num_threads(), numba.get_num_threads()
    out = tmp_path / "out"
    args = recipe.parse_args(["--tiny", "--out", str(out)])
    assert args.task == "Star6-v2" and args.frames == recipe.TINY["frames"]

    try:
        summary = recipe.train(args)
    finally:
        torch.set_num_threads(threads[0])  # the recipe sets both for the process
        numba.set_num_threads(threads[1])

    iterations = args.frames // args.frames_per_batch
    assert summary["frames"] == args.frames and summary["iterations"] == iterations
    with (out / "progress.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["frames"]) for r in rows] == [
        args.frames_per_batch * (i + 1) for i in range(iterations)
    ]
    for row in rows:
        for key in ("loss_objective", "loss_critic", "loss_entropy", "wall_s"):
            assert math.isfinite(float(row[key])), (key, row)
        # 50-step episodes: every batch of 200 frames ends four of them, with a finite return
        assert int(row["episodes"]) == args.frames_per_batch // args.max_cycles
        assert math.isfinite(float(row["episode_reward_mean"]))
    saved = torch.load(out / "policy.pt", weights_only=False)
    assert saved["obs_loc"].shape[-1] == saved["obs_scale"].shape[-1] == 29
    written = json.loads((out / "summary.json").read_text())
    assert written["frames"] == args.frames
    evaluation = written["eval"]
    assert evaluation["n_episodes"] == args.eval_episodes
    assert evaluation["first_seed"] == args.eval_seed
    assert 0.0 <= evaluation["success_rate"] <= 1.0
    assert "torchvision" not in sys.modules  # an MLP run never imports it (see test_benchmarl)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_the_trained_policy_acts_through_the_harness_interface():
    """The evaluation wrapper is a policy of the harness: dict in, dict of bounded actions out,
    deterministic; and batched, so the harness uses its batched backend."""
    import numpy as np

    from formation_env.baselines.policies import BatchPolicy, Policy

    recipe = _recipe()
    args = recipe.Args(tiny=True, norm_steps=10)
    env = recipe.make_env(args)
    policy, _, _ = recipe.build(args, env)
    norm = env.transform[-1]
    pz = env.base_env._env
    obs, _ = pz.reset(seed=3)
    wrapped = recipe.TorchRLPolicy(pz, policy, norm.loc, norm.scale)
    assert isinstance(wrapped, Policy) and isinstance(wrapped, BatchPolicy)
    first, again = wrapped.act(obs), wrapped.act(obs)
    assert sorted(first) == sorted(pz.possible_agents)
    for agent, action in first.items():
        assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)
        np.testing.assert_array_equal(action, again[agent])


def test_the_flags_and_their_checks():
    recipe = _recipe()
    assert recipe.parse_args([]) == recipe.Args()
    assert recipe.Args(tiny=True) == recipe.parse_args(["--tiny"])
    args = recipe.parse_args(["--task", "Ellipse5-v2", "--no-centralised-critic", "--seed", "3"])
    assert (args.task, args.centralised_critic, args.seed) == ("Ellipse5-v2", False, 3)
    for bad in (["--frames", "0"], ["--frames-per-batch", "250", "--minibatch-size", "100"]):
        with pytest.raises(ValueError):
            recipe._check(recipe.parse_args(bad))
