"""SB3 callbacks of the PPO recipe: progress bar, formation metrics, evaluation, checkpoints.

All subclass :class:`stable_baselines3.common.callbacks.BaseCallback`. Checkpoints embed
the VecNormalize statistics (:func:`formation_env.training.policy.write_extras`), so every file they
write is a complete policy that ``ppo:PATH`` and ``--resume`` load by themselves.

Evaluation is the evaluation harness's (:func:`formation_env.baselines.evaluate.
evaluate_batch`): the held-out seeds run as one batch of swarms in the batched core, swarm
j reset exactly as ``env.reset(seed=seeds[j])`` of the PettingZoo env resets it, so the
episodes, the metrics and their keys are those of ``formation-env evaluate`` (the table of
keys is in :mod:`formation_env.baselines.evaluate`), at one policy forward pass for all
robots of all seeds per step.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.callbacks import BaseCallback

from formation_env.config import TaskConfig

__all__ = [
    "EVAL_LOG_KEYS",
    "batched_evaluate",
    "save_checkpoint",
    "ProgressBarCallback",
    "FormationMetricsCallback",
    "PeriodicEvalCallback",
    "CheckpointCallback",
]


def batched_evaluate(
    act: Callable[[NDArray[np.float32]], NDArray[Any]],
    config: TaskConfig,
    seeds: Sequence[int],
    max_cycles: int | None = None,
) -> dict[str, float]:
    """Play one episode per seed, all seeds at once; the harness's summary means.

    A thin alias of :func:`formation_env.baselines.evaluate.evaluate_batch` (kept for
    callers of the earlier name), without the intervals.

    Args:
        act: ``(M, obs_dim)`` raw observations -> ``(M, 2)`` actions.
        config: the task.
        seeds: one episode per seed (the PettingZoo env's ``reset(seed=...)`` episodes).
        max_cycles: episode length (default ``config.max_cycles``).

    Returns:
        :data:`~formation_env.baselines.evaluate.SUMMARY_KEYS`: ``success_rate``,
        ``final_mean_distance``, ``final_spacing_error``, ``mean_return`` ... (the table
        of :mod:`formation_env.baselines.evaluate`).
    """
    from formation_env.baselines.evaluate import evaluate_batch, summary_means

    return summary_means(evaluate_batch(act, config, seeds, max_cycles=max_cycles))


def _vecnormalize_stats(venv: Any) -> dict[str, Any] | None:
    """The VecNormalize in ``venv``'s wrapper chain, as JSON-ready statistics."""
    from stable_baselines3.common.vec_env import VecNormalize

    v = venv
    while v is not None and not isinstance(v, VecNormalize):
        v = getattr(v, "venv", None)
    if v is None:
        return None
    return {
        "norm_obs": bool(v.norm_obs),
        "norm_reward": bool(v.norm_reward),
        "clip_obs": float(v.clip_obs),
        "clip_reward": float(v.clip_reward),
        "gamma": float(v.gamma),
        "epsilon": float(v.epsilon),
        "obs_rms": {
            "mean": v.obs_rms.mean.tolist(),
            "var": v.obs_rms.var.tolist(),
            "count": float(v.obs_rms.count),
        },
        "ret_rms": {
            "mean": float(v.ret_rms.mean),
            "var": float(v.ret_rms.var),
            "count": float(v.ret_rms.count),
        },
    }


def save_checkpoint(
    model: Any,
    path: str | Path,
    meta: dict[str, Any] | None = None,
) -> Path:
    """``model.save`` plus the VecNormalize statistics and ``meta`` inside the zip.

    Args:
        model: the PPO model (its env carries the VecNormalize).
        path: destination ``.zip``.
        meta: JSON-ready task/run description stored beside the statistics.

    Adam's state stays in the file: ``--resume`` needs it, and SB3's loader insists on it.
    The file is written under a temporary name and renamed, so it is complete or absent.
    """
    import os

    from formation_env.training.policy import write_extras

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # written whole under a temporary name, then renamed: an interrupted save never leaves
    # a truncated checkpoint under the final name (the previous one stays)
    tmp = path.with_name(f".{path.stem}.part.zip")
    try:
        model.save(tmp)
        extras = dict(meta or {})
        extras["vecnormalize"] = _vecnormalize_stats(model.get_env())
        extras["num_timesteps"] = int(model.num_timesteps)
        write_extras(tmp, extras)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


class ProgressBarCallback(BaseCallback):
    """A tqdm progress bar over environment steps (SB3's own needs ``rich``, ours does not)."""

    def __init__(self, total_timesteps: int) -> None:
        super().__init__()
        self.total = int(total_timesteps)
        self._bar: Any = None
        self._last = 0

    def _on_training_start(self) -> None:
        from formation_env._progress import progress_bar

        self._last = self.num_timesteps
        self._bar = progress_bar(
            total=self.total, initial=self.num_timesteps, unit="step", smoothing=0.1
        )

    def _on_step(self) -> bool:
        if self._bar is not None:
            self._bar.update(self.num_timesteps - self._last)
            self._last = self.num_timesteps
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class FormationMetricsCallback(BaseCallback):
    """Logs the episode-end formation metrics and reward terms that the adapter reports.

    Reads ``infos[k]["formation"]`` and ``infos[k]["reward_terms"]`` of finished episodes
    (see :mod:`formation_env.training.vec_adapter`) and records their means under ``formation/`` and
    ``reward_terms/`` at every rollout end; the env-steps/s counter goes to ``time/``.
    """

    def __init__(self) -> None:
        super().__init__()
        self._sums: dict[str, float] = {}
        self._counts: dict[str, int] = {}
        self._swarm_ok: list[float] = []
        self._t0 = 0.0
        self._steps0 = 0

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()
        self._steps0 = self.num_timesteps

    def _add(self, key: str, value: float) -> None:
        self._sums[key] = self._sums.get(key, 0.0) + float(value)
        self._counts[key] = self._counts.get(key, 0) + 1

    def _on_step(self) -> bool:
        dones = self.locals.get("dones")
        if dones is None or not np.any(dones):
            return True
        infos = self.locals.get("infos", [])
        for k in np.nonzero(dones)[0].tolist():
            info = infos[k]
            for name, v in info.get("formation", {}).items():
                self._add(f"formation/{name}", v)
            for name, v in info.get("reward_terms", {}).items():
                self._add(f"reward_terms/{name}", v)
        return True

    def _on_rollout_end(self) -> None:
        for key, total in self._sums.items():
            self.logger.record(key, total / max(self._counts[key], 1))
        self._sums.clear()
        self._counts.clear()
        wall = time.perf_counter() - self._t0
        if wall > 0:
            self.logger.record("time/env_steps_per_s", (self.num_timesteps - self._steps0) / wall)


#: what every periodic evaluation logs under ``eval/`` (its eval.csv row has every key)
EVAL_LOG_KEYS: tuple[str, ...] = (
    "success_rate",
    "final_mean_distance",
    "final_spacing_error",
    "final_saturated_spring_error",
    "fraction_in_formation",
    "mean_return",
)


class PeriodicEvalCallback(BaseCallback):
    """Evaluates the deterministic policy on held-out seeds; keeps the best model.

    Each evaluation is :func:`batched_evaluate` (the harness's rollout, metrics and keys);
    its row in ``csv_path`` and :attr:`history` is those means plus ``eval_wall_s``,
    ``timesteps`` and ``wall_s``.

    Args:
        config: the evaluation task (the registry's, full episode length).
        seeds: held-out evaluation seeds (disjoint from training: training swarms draw
            from ``SeedSequence(seed)`` children, never from integer reset seeds).
        eval_freq: evaluate every this many environment (robot) steps.
        best_path: where to save the best checkpoint (by success rate, then distance).
        csv_path: learning-curve file (one row per evaluation).
        meta: stored in the saved checkpoint.
        extra_features: the policy sees :func:`formation_env.training.policy.augment_obs` features.
    """

    def __init__(
        self,
        config: TaskConfig,
        seeds: Sequence[int],
        eval_freq: int,
        best_path: str | Path | None = None,
        csv_path: str | Path | None = None,
        meta: dict[str, Any] | None = None,
        extra_features: bool = False,
    ) -> None:
        super().__init__()
        self.extra_features = extra_features
        self.config = config
        self.seeds = list(seeds)
        self.eval_freq = int(eval_freq)
        self.best_path = None if best_path is None else Path(best_path)
        self.csv_path = None if csv_path is None else Path(csv_path)
        self.meta = meta or {}
        self.best_key: tuple[float, float] | None = None
        self.history: list[dict[str, float]] = []
        self._next = 0
        self._t0 = 0.0

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()
        self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq

    def _act(self, obs: NDArray[np.float32]) -> NDArray[Any]:
        from stable_baselines3.common.vec_env import VecNormalize

        from formation_env.training.policy import augment_obs, central_state_dim, pad_state

        env = self.model.get_env()
        if self.extra_features:
            obs = augment_obs(obs)
        obs = pad_state(obs, central_state_dim(self.meta))
        x = env.normalize_obs(obs) if isinstance(env, VecNormalize) else obs
        actions, _ = self.model.policy.predict(x, deterministic=True)
        return actions

    def evaluate_now(self) -> dict[str, float]:
        """Run the evaluation, log it, update the best model."""
        t = time.perf_counter()
        res = batched_evaluate(self._act, self.config, self.seeds)
        res["eval_wall_s"] = time.perf_counter() - t
        res["timesteps"] = float(self.num_timesteps)
        res["wall_s"] = time.perf_counter() - self._t0
        self.history.append(res)
        for k in EVAL_LOG_KEYS:
            self.logger.record(f"eval/{k}", res[k])
        key = (res["success_rate"], -res["final_mean_distance"])
        if self.best_path is not None and (self.best_key is None or key > self.best_key):
            self.best_key = key
            save_checkpoint(self.model, self.best_path, {**self.meta, "eval": res})
        if self.csv_path is not None:
            self._append_row(res)
        if self.verbose:
            print(
                f"[eval {self.num_timesteps}] success {res['success_rate']:.2f} "
                f"dist {res['final_mean_distance']:.4f} "
                f"spacing {res['final_spacing_error']:.4f} "
                f"spring {res['final_saturated_spring_error']:.4f}"
            )
        return res

    def _append_row(self, res: dict[str, float]) -> None:
        """Add a row to the learning curve, rewriting the small file whole (then renaming),
        so that an interrupted run never leaves a half-written row."""
        import io
        import os

        assert self.csv_path is not None
        self.csv_path.parent.mkdir(parents=True, exist_ok=True)
        old = self.csv_path.read_text() if self.csv_path.exists() else ""
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(res))
        if not old:
            w.writeheader()
        w.writerow(res)
        tmp = self.csv_path.with_name(f".{self.csv_path.name}.part")
        try:
            tmp.write_text(old + buf.getvalue(), newline="")
            os.replace(tmp, self.csv_path)
        finally:
            if tmp.exists():
                tmp.unlink()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.evaluate_now()
        return True


class CheckpointCallback(BaseCallback):
    """Saves a resumable checkpoint (weights, optimizer, VecNormalize) every ``save_freq`` steps.

    Args:
        save_freq: environment (robot) steps between checkpoints.
        directory: where ``step_<T>.zip`` and ``last.zip`` go.
        meta: stored in each checkpoint (task, arguments).
    """

    def __init__(self, save_freq: int, directory: str | Path, meta: dict[str, Any] | None = None):
        super().__init__()
        self.save_freq = int(save_freq)
        self.directory = Path(directory)
        self.meta = meta or {}
        self._next = 0

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.save_freq + 1) * self.save_freq

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.save_freq
            step_path = self.directory / f"step_{self.num_timesteps}.zip"
            save_checkpoint(self.model, step_path, self.meta)
            save_checkpoint(self.model, self.directory / "last.zip", self.meta)
        return True
