"""One evaluation loop, one set of metric keys: the SB3 recipe's periodic evaluation, the
RLlib recipe's and the harness behind ``formation-env evaluate`` give the same numbers
under the same keys for the same policy and seeds.

Why: the periodic evaluation used to run its own loop and report ``spring_error`` /
``mean_reward`` where the harness reports ``final_saturated_spring_error`` /
``mean_return``, so a learning curve and a results table could not be compared.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.logger import Logger

from formation_env.baselines.analytic import AnalyticPolicy
from formation_env.baselines.evaluate import (
    METRICS,
    SUMMARY_KEYS,
    evaluate,
    evaluate_batch,
    summary_means,
)
from formation_env.baselines.policies import ArrayPolicy
from formation_env.baselines.tasks import make_env, resolve_task
from formation_env.config import TaskConfig
from formation_env.training.callbacks import PeriodicEvalCallback, batched_evaluate

TASK = "Star6-v1"
SEEDS = [3, 4, 5]
STEPS = 80


def _linear(obs: np.ndarray) -> np.ndarray:
    """A fixed deterministic policy: ``tanh`` of a seeded linear map of the observation."""
    w = np.random.default_rng(0).normal(0.0, 0.5, (obs.shape[-1], 2)).astype(np.float32)
    return np.tanh(np.asarray(obs, dtype=np.float32) @ w)


class LinearPolicy(ArrayPolicy):
    """:func:`_linear` as a harness policy."""

    def reset_batch(self, seeds: Any) -> None:
        """Memoryless."""

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        B, N, D = obs.shape
        return _linear(obs.reshape(B * N, D)).reshape(B, N, 2)


def _config() -> TaskConfig:
    _, kwargs = resolve_task(TASK, max_cycles=STEPS)
    return TaskConfig.from_kwargs(**kwargs)


def _same(a: dict[str, float], b: dict[str, float], keys: tuple[str, ...]) -> None:
    for k in keys:
        x, y = float(a[k]), float(b[k])
        assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=1e-12, abs=0), k


def _callback(tmp_path: Path) -> PeriodicEvalCallback:
    """The recipe's callback on a stand-in model whose policy is :func:`_linear`."""
    model = SimpleNamespace(
        logger=Logger(folder=None, output_formats=[]),
        num_timesteps=1234,
        get_env=lambda: None,
        policy=SimpleNamespace(predict=lambda x, deterministic: (_linear(x), None)),
    )
    cb = PeriodicEvalCallback(_config(), SEEDS, eval_freq=10, csv_path=tmp_path / "eval.csv")
    cb.init_callback(model)  # type: ignore[arg-type]
    cb.num_timesteps = model.num_timesteps  # what SB3 sets before each step's callback
    return cb


@pytest.mark.parametrize("backend", ["env", "batch"])
def test_periodic_evaluation_equals_the_harness_key_for_key(tmp_path: Path, backend: str) -> None:
    row = _callback(tmp_path).evaluate_now()
    res = evaluate(LinearPolicy, TASK, SEEDS, max_cycles=STEPS, backend=backend)
    assert res.backend == backend
    _same(row, res.summary, SUMMARY_KEYS)
    assert set(row) == {*SUMMARY_KEYS, "eval_wall_s", "timesteps", "wall_s"}
    assert row["timesteps"] == 1234.0 and row["n_episodes"] == len(SEEDS)
    # not a vacuous comparison: the policy moves the robots and the metrics are finite
    assert math.isfinite(row["final_mean_distance"]) and row["final_mean_distance"] > 0
    assert math.isfinite(row["final_spacing_error"]) and math.isfinite(row["mean_return"])


def test_random_shape_episodes_agree_to_round_off() -> None:
    """A new shape per swarm: the batched core steps swarms of different shapes together
    (padded polynomials), whose sums round differently from one swarm at a time."""
    _, kwargs = resolve_task("RandomShape-v1", max_cycles=STEPS)
    batched = evaluate_batch(_linear, TaskConfig.from_kwargs(**kwargs), SEEDS)
    env = evaluate(LinearPolicy, "RandomShape-v1", SEEDS, max_cycles=STEPS).summary
    assert env["n_episodes"] == batched["n_episodes"] == len(SEEDS)
    for k in SUMMARY_KEYS:
        if math.isnan(env[k]):
            assert math.isnan(batched[k]), k
        else:
            assert batched[k] == pytest.approx(env[k], rel=1e-7, abs=1e-12), k


def test_eval_csv_has_the_harness_keys(tmp_path: Path) -> None:
    cb = _callback(tmp_path)
    first, second = cb.evaluate_now(), cb.evaluate_now()
    with (tmp_path / "eval.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2
    assert list(rows[0]) == [*SUMMARY_KEYS, "eval_wall_s", "timesteps", "wall_s"]
    assert float(rows[1]["success_rate"]) == second["success_rate"] == first["success_rate"]
    assert not {"spring_error", "mean_reward"} & set(rows[0])


def test_batched_evaluate_is_the_harness_summary() -> None:
    res = batched_evaluate(_linear, _config(), SEEDS)
    assert tuple(res) == SUMMARY_KEYS
    full = evaluate_batch(_linear, _config(), SEEDS)
    assert res == summary_means(full)
    assert {f"{k}_ci_low" for k in METRICS} <= set(full)
    shorter = batched_evaluate(_linear, _config(), SEEDS, max_cycles=STEPS // 2)
    assert shorter["final_mean_distance"] != res["final_mean_distance"]


def test_reference_policy_through_evaluate_batch_equals_evaluate() -> None:
    """A stateful batched policy (the reference controller) runs through the same loop."""
    _, kwargs = resolve_task(TASK, max_cycles=STEPS)
    env = make_env(kwargs)
    env.reset(seed=SEEDS[0])
    direct = evaluate_batch(AnalyticPolicy(env, "robust"), _config(), SEEDS)
    harness = evaluate("reference", TASK, SEEDS, max_cycles=STEPS).summary
    _same(direct, harness, tuple(harness))


def test_rllib_recipe_evaluation_has_the_same_keys_and_numbers(monkeypatch, tmp_path) -> None:
    """The RLlib recipe's ``_evaluate`` (a stand-in RLModule computing :func:`_linear`)
    gives the SB3 periodic evaluation's row, key for key (without Ray)."""
    torch = pytest.importorskip("torch")
    from formation_env.training import ppo, rllib_ppo

    class Module:
        def forward_inference(self, batch: dict[str, Any]) -> dict[str, Any]:
            mean = _linear(batch["obs"].numpy())
            return {"action_dist_inputs": torch.from_numpy(np.concatenate([mean, mean], 1))}

    real = ppo.task_env_kwargs
    monkeypatch.setattr(
        ppo,
        "task_env_kwargs",
        lambda task, pool_seed=0: {**real(task, pool_seed), "max_cycles": STEPS},
    )
    args = rllib_ppo.Args(task=TASK, eval_episodes=len(SEEDS), eval_seed_start=SEEDS[0])
    got = rllib_ppo._evaluate(SimpleNamespace(get_module=lambda _id: Module()), args)
    row = _callback(tmp_path).evaluate_now()
    assert tuple(got) == SUMMARY_KEYS
    _same(got, row, SUMMARY_KEYS)


def test_learning_curve_readers_accept_old_and_new_files(tmp_path: Path) -> None:
    from formation_env.training.report import plot_learning_curve
    from formation_env.training.seed_report import read_curve

    old = tmp_path / "old" / "eval.csv"
    old.parent.mkdir()
    old.write_text(
        "success_rate,final_mean_distance,final_max_distance,min_pair_distance,spring_error,"
        "fraction_in_formation,mean_reward,spacing_error,eval_wall_s,timesteps,wall_s\n"
        "0.5,0.1,0.2,0.05,0.3,0.0,-0.4,0.02,1.0,1000,5.0\n"
    )
    new = tmp_path / "new" / "eval.csv"
    new.parent.mkdir()
    new.write_text(
        ",".join([*SUMMARY_KEYS, "eval_wall_s", "timesteps", "wall_s"])
        + "\n"
        + ",".join(["0.25"] * (len(SUMMARY_KEYS) + 3))
        + "\n"
    )
    legacy = read_curve(old.parent)
    assert legacy["final_spacing_error"][0] == 0.02 and "spacing_error" not in legacy
    assert legacy["spring_error"][0] == 0.3  # no harness counterpart of the same quantity
    fresh = read_curve(new)
    assert set(fresh) == {*SUMMARY_KEYS, "eval_wall_s", "timesteps", "wall_s"}
    assert fresh["spacing_error"][0] == 0.25  # a new file's spacing_error is the harness's
    out = tmp_path / "curve.png"
    plot_learning_curve({"old": old, "new": new}, out, "both")
    assert out.stat().st_size > 0
