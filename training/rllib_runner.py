"""An RLlib env runner that samples the robot slots as arrays, and hands RLlib its episodes.

Why: RLlib's ``SingleAgentEnvRunner`` keeps one episode object per vector slot and, on
every step, splits observations, actions and model outputs into per-slot items, appends
them to each episode and runs its connector pipelines item by item. On the robot slots
(:mod:`formation_env.training.robot_slots`, 192 slots for 32 six-robot swarms) that per-slot
Python is about 40 µs per robot-step, so RLlib sampled at 0.28x the SB3 adapter's rate,
with the simulator a few percent of it.

:class:`BatchedSlotEnvRunner` keeps RLlib's env runner (its env, module, weight sync,
metrics and episode types) and replaces only its timestep sampling loop: one batched
forward pass of the module for all slots, the action distribution's sample and log-prob on
the batch, one env step, the results written into ``(T, S, ...)`` arrays. At the end of the
call the arrays are cut into RLlib ``SingleAgentEpisode`` chunks, one per slot and episode
segment, with the ids, start times and ``truncated`` flags RLlib's own runner would give
them, so the PPO learner (RLlib's, unchanged) cannot tell the difference
(``tests/test_rllib_slots.py`` compares the two runners' episodes on the same seeds).

What it does not do: RLlib's env-to-module and module-to-env connector pipelines are not
run (the recipe's module normalises its input itself, and the slots clip the actions), and
the per-episode callbacks are not called. ``sample(num_episodes=...)`` and random actions
fall back to RLlib's loop.
"""

from __future__ import annotations

import uuid
from typing import Any, NamedTuple

import numpy as np
import torch
from ray.rllib.core.columns import Columns
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
from ray.rllib.env.single_agent_episode import SingleAgentEpisode

__all__ = ["Rollout", "BatchedSlotEnvRunner"]


class Rollout(NamedTuple):
    """One ``sample()`` call's arrays, step-major: ``T`` env steps of ``S`` slots."""

    obs: np.ndarray  # (T, S, D) the observation each step acted on
    actions: np.ndarray  # (T, S, A) sampled (unclipped: the env clips)
    logp: np.ndarray  # (T, S) log-probability of the actions
    dist_inputs: np.ndarray  # (T, S, K) the action distribution's inputs
    rewards: np.ndarray  # (T, S) float32
    terminated: np.ndarray  # (T, S) the step ended the slot's episode by termination
    truncated: np.ndarray  # (T, S) ... by truncation
    resetting: np.ndarray  # (T, S) the step was a NEXT_STEP reset step (no timestep)


class BatchedSlotEnvRunner(SingleAgentEnvRunner):
    """``SingleAgentEnvRunner`` whose timestep sampling is batched over the vector's slots."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        mode = None if self.env is None else self.env.metadata.get("autoreset_mode")
        if self.env is not None and getattr(mode, "value", mode) != "NextStep":
            raise ValueError(
                f"BatchedSlotEnvRunner needs a vector env with NEXT_STEP autoreset (as "
                f"RLlib's own runner does), got autoreset_mode={mode!r}"
            )
        self._batched_obs: np.ndarray | None = None  # (S, D) the slots' current observations
        self._slot_ids: list[str] = []  # the episode id each slot is in
        self._slot_t: np.ndarray = np.zeros(0, np.int64)  # steps already done in it
        self._slot_resetting: np.ndarray = np.zeros(0, bool)  # next step is a reset step

    # ------------------------------------------------------------------ state
    def _batched_reset(self) -> None:
        obs, _ = self.env.reset(seed=self._seed if self._needs_initial_reset else None)
        self._needs_initial_reset = False
        self._batched_obs = np.asarray(obs, dtype=np.float32)
        self._slot_ids = [uuid.uuid4().hex for _ in range(self.num_envs)]
        self._slot_t = np.zeros(self.num_envs, np.int64)
        self._slot_resetting = np.zeros(self.num_envs, bool)
        self._ongoing_episodes_for_metrics.clear()

    # ------------------------------------------------------------------ sampling
    def _sample(
        self,
        *,
        num_timesteps: int | None = None,
        num_episodes: int | None = None,
        explore: bool,
        random_actions: bool = False,
        force_reset: bool = False,
    ) -> list[SingleAgentEpisode]:
        if num_timesteps is None or random_actions or self.module is None:
            self._batched_obs = None  # RLlib's loop owns the env now: reset ours next time
            return super()._sample(
                num_timesteps=num_timesteps,
                num_episodes=num_episodes,
                explore=explore,
                random_actions=random_actions,
                force_reset=force_reset,
            )
        if force_reset or self._batched_obs is None:
            self._batched_reset()
        S = self.num_envs
        dist_cls = (
            self.module.get_exploration_action_dist_cls()
            if explore
            else self.module.get_inference_action_dist_cls()
        )
        rows: dict[str, list[np.ndarray]] = {name: [] for name in Rollout._fields}
        ts = 0
        while ts < num_timesteps:
            obs = self._batched_obs
            with torch.no_grad():
                batch = {Columns.OBS: torch.from_numpy(obs)}
                out = (
                    self.module.forward_exploration(batch)
                    if explore
                    else self.module.forward_inference(batch)
                )
                inputs = out[Columns.ACTION_DIST_INPUTS]
                dist = dist_cls.from_logits(inputs)
                if not explore:
                    dist = dist.to_deterministic()
                actions = dist.sample()
                logp = dist.logp(actions)
            act = actions.numpy()
            resetting = self._slot_resetting
            next_obs, reward, terminated, truncated, _ = self.env.step(act)
            terminated = np.asarray(terminated, bool)
            truncated = np.asarray(truncated, bool)
            for name, value in (
                ("obs", obs),
                ("actions", act),
                ("logp", logp.numpy()),
                ("dist_inputs", inputs.numpy()),
                ("rewards", np.asarray(reward, np.float32)),
                ("terminated", terminated),
                ("truncated", truncated),
                ("resetting", resetting),
            ):
                rows[name].append(value)
            ts += int(S - resetting.sum())
            self._slot_resetting = (terminated | truncated) & ~resetting
            self._batched_obs = np.asarray(next_obs, dtype=np.float32)
        episodes, finished = self._cut_episodes(
            Rollout(**{name: np.stack(values) for name, values in rows.items()})
        )
        self._done_episodes_for_metrics.extend(e for e in episodes if e.is_done)
        for e in episodes:
            if not e.is_done:
                self._ongoing_episodes_for_metrics[e.id_].append(e)
        self._log_env_steps(metric=self._metrics_num_env_steps_sampled, num_steps=ts)
        self._increase_sampled_metrics(ts, finished)
        return episodes

    def _cut_episodes(self, rollout: Rollout) -> tuple[list[SingleAgentEpisode], int]:
        """The rollout's arrays as RLlib episode chunks: per slot, one chunk per segment."""
        obs, act, logp, dist, reward = rollout[:5]
        terminated, truncated, resetting = rollout[5:]
        T, S = reward.shape
        episodes: list[SingleAgentEpisode] = []
        finished = 0
        last_obs = self._batched_obs  # (S, D) observation after the last step
        for s in range(S):
            start = 0
            # a reset step (NEXT_STEP autoreset) is no timestep: it splits the slot's rows
            # into segments, and the reset observation it returns begins the next one
            for stop in np.nonzero(resetting[:, s])[0].tolist() + [T]:
                if stop > start:
                    ended_by_term = bool(terminated[stop - 1, s])
                    done = ended_by_term or bool(truncated[stop - 1, s])
                    # the observation after the segment's last step (the final one if it
                    # ended the episode: NEXT_STEP returns it, and resets on the next step)
                    nxt = last_obs[s] if stop == T else obs[stop, s]
                    seg = slice(start, stop)
                    episodes.append(
                        SingleAgentEpisode(
                            id_=self._slot_ids[s],
                            observations=[*obs[seg, s], nxt],
                            actions=list(act[seg, s]),
                            rewards=list(reward[seg, s]),
                            extra_model_outputs={
                                Columns.ACTION_LOGP: list(logp[seg, s]),
                                Columns.ACTION_DIST_INPUTS: list(dist[seg, s]),
                            },
                            terminated=ended_by_term,
                            truncated=done and not ended_by_term,
                            t_started=int(self._slot_t[s]),
                            len_lookback_buffer=0,
                            observation_space=self.env.single_observation_space,
                            action_space=self.env.single_action_space,
                        )
                    )
                    if done:
                        finished += 1
                        self._slot_ids[s] = uuid.uuid4().hex
                        self._slot_t[s] = 0
                    else:
                        self._slot_t[s] += stop - start
                start = stop + 1
        if self.episodes_to_numpy:
            episodes = [e.to_numpy() for e in episodes]
        return episodes, finished
