"""RLlib PPO on the multi-agent route: a two-iteration run on local Ray that checkpoints,
resumes and is evaluated by the package's harness; the plain Gymnasium ids inside RLlib env
runners and Ray tasks.

Runs in the rllib extra's environment: ``python -m pytest -m ray``.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")

from formation_env.cli import main  # noqa: E402
from formation_env.ray_backend import init_ray  # noqa: E402


@pytest.fixture(scope="module")
def local_ray():
    init_ray(num_cpus=2)
    yield
    ray.shutdown()


_SMALL = [
    "--task", "ellipse5_v1", "--train-batch-size", "2000", "--minibatch-size", "200",
    "--num-epochs", "1", "--num-env-runners", "1", "--train-max-cycles", "100",
    "--env-layout", "multi_agent", "--num-envs-per-runner", "1",
    "--eval-every", "2", "--eval-episodes", "2", "--checkpoint-every", "1",
]  # fmt: skip


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_rllib_ppo_trains_checkpoints_resumes_and_evaluates(local_ray, tmp_path):
    from formation_env.baselines.evaluate import compare

    out = ["--out", str(tmp_path), "--run-name", "run"]
    assert main(["train", "--backend", "rllib", *_SMALL, "--timesteps", "4000", *out]) == 0
    run = tmp_path / "run"
    rows = _rows(run / "progress.csv")
    assert [int(r["robot_steps"]) for r in rows] == [2000, 4000]  # 5 robots x 400 env steps
    assert [int(r["iteration"]) for r in _rows(run / "eval.csv")] == [2]
    assert (run / "checkpoints" / "last" / "formation_env.json").is_file()
    assert any((run / "tb").iterdir())

    # resume: the step counters and the iteration continue from the checkpoint
    last = run / "checkpoints" / "last"
    assert main(["train", "--backend", "rllib", *_SMALL, "--timesteps", "6000",
                 "--resume", str(last)]) == 0  # fmt: skip
    rows = _rows(run / "progress.csv")
    assert [(int(r["iteration"]), int(r["robot_steps"])) for r in rows][-1] == (3, 6000)

    # the checkpoint through the harness: batched and per-env rollouts give the same records
    spec = f"rllib:{run / 'final'}"
    batch = compare([spec], "ellipse5_v1", [0, 1], max_cycles=40, backend="batch")
    env = compare([spec], "ellipse5_v1", [0, 1], max_cycles=40, backend="env")
    (label,) = batch
    assert batch[label].episodes == env[label].episodes
    assert np.isfinite(batch[label].summary["final_mean_distance"])
    ev = ["--max-cycles", "40", "--no-figures", "--out", str(tmp_path / "ev")]
    assert (
        main(["evaluate", "--policy", spec, "--task", "ellipse5_v1", "--episodes", "2", *ev]) == 0
    )


def test_plain_id_in_rllib_env_runners_and_ray_tasks(local_ray):
    import gymnasium
    from rllib_smoke import sampled_steps_of_one_iteration

    @ray.remote
    def make_here() -> tuple[int, ...]:
        return gymnasium.make("formation_env/Ellipse5-v0").observation_space.shape

    assert (
        ray.get(make_here.remote())
        == gymnasium.make("formation_env/Ellipse5-v0").observation_space.shape
    )

    assert sampled_steps_of_one_iteration("formation_env/Ellipse5-v0") >= 100


def test_env_runners_restart_on_a_cluster_only():
    """On one machine a crashed env runner is a bug to see, and restarts make Ray log an
    error-level ``core_worker.cc`` line on every run; on a cluster they pay."""
    from formation_env.training.rllib_ppo import Args, build_config

    assert build_config(Args(task="Ellipse5-v1")).restart_failed_env_runners is False
    cluster = build_config(Args(task="Ellipse5-v1", address="auto"))
    assert cluster.restart_failed_env_runners is True
