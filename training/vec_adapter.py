"""A stable-baselines3 ``VecEnv`` over the batched core: one slot per robot (parameter sharing).

Why a native adapter: SB3's ``VecEnv`` is a flat list of independent slots and one policy
acts for all of them. Making every robot of every swarm a slot is exactly parameter
sharing, and the batched :class:`formation_env.core.FormationCore` already steps B swarms ×
N robots in one numpy call, so the adapter only reshapes ``(B·N, 2)`` actions into
``(B, N, 2)`` and back. There is no per-robot Python loop on the hot path except building
SB3's list of info dicts (which SB3 requires).

Slot ``b·N + i`` is robot ``i`` of swarm ``b``. All robots of a swarm truncate together at
``max_cycles``; the adapter then reports ``dones = True`` for the swarm's N slots with
``infos[k]["TimeLimit.truncated"] = True`` and ``infos[k]["terminal_observation"]``, so
PPO bootstraps the value there (the episode did not really end: formation is a
maintenance task), and resets the swarm in the same call (SB3's autoreset convention).

At the end of an episode each of the swarm's slots also gets ``infos[k]["formation"]``
(final distance to the curve, spring error, in-formation flags of the robot and of the
whole swarm) and ``infos[k]["reward_terms"]`` (episode mean of every unweighted reward
term), which :class:`formation_env.training.callbacks.FormationMetricsCallback` logs to TensorBoard.

The reward is the task's, as the env computes it (``reward_weights`` of the task, or the
weights given): this adapter batches and reshapes, it computes no reward term. Every term
a recipe may weight (the learning terms of the v2 tasks included) is a term of the env
(:mod:`formation_env.rewards`), so SB3, TorchRL, BenchMARL and RLlib train on one reward.

Two input-side options (both off by default, both recorded in the checkpoint so that
:class:`formation_env.training.policy.PPOPolicy` reproduces them):

- ``extra_features``: appends :func:`formation_env.training.policy.augment_obs`'s fine
  distance features, a function of the observation alone (part of the policy's input
  layer, not of the task).
- ``central_state``: appends the swarm's global state (the PettingZoo env's ``state()``,
  ``N·obs_dim + 1`` values, the same for all the swarm's slots) to every slot's
  observation, for the centralised critic of
  :mod:`formation_env.training.central_critic`; the actor never reads it.

Seeding: ``seed(s)`` (called by ``PPO(seed=s)``) derives one Generator per swarm from
``numpy.random.SeedSequence(s)``; each swarm then draws its whole stream of episodes from
its own Generator, so a run is a deterministic function of the seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from formation_env.config import TaskConfig
from formation_env.core.layout import obs_bounds
from formation_env.core.sim import FormationCore
from formation_env.training.policy import EXTRA_FEATURES, augment_obs

__all__ = ["FormationSB3VecEnv"]


class FormationSB3VecEnv(VecEnv):
    """B swarms × N robots as ``B·N`` SB3 slots sharing one policy.

    Args:
        num_swarms: B, the number of swarms simulated together.
        seed: seed of the per-swarm Generators (``None``: fresh OS entropy). ``seed()``
            may reseed later; the new seed applies at the next ``reset()``.
        config: a whole :class:`~formation_env.config.TaskConfig`; otherwise
            ``env_kwargs`` build one (the keyword arguments of the PettingZoo env).
        extra_features: append the fine distance features (see module doc).
        central_state: append the swarm state to each observation (see module doc).
        **env_kwargs: task arguments (``shape``, ``n_robots``, ``max_cycles``, ...).
    """

    def __init__(
        self,
        num_swarms: int = 16,
        seed: int | None = None,
        config: TaskConfig | None = None,
        extra_features: bool = False,
        central_state: bool = False,
        **env_kwargs: Any,
    ) -> None:
        if config is None:
            config = TaskConfig.from_kwargs(**env_kwargs)
        elif env_kwargs:
            config = TaskConfig.from_kwargs(config=config, **env_kwargs)
        self.config = config
        self.num_swarms = int(num_swarms)
        self.n_robots = config.n_robots
        self.core = FormationCore(config, self.num_swarms)
        self.render_mode = None
        low, high = obs_bounds(config)
        self.extra_features = bool(extra_features)
        if self.extra_features:
            low = np.concatenate([low, -np.ones(len(EXTRA_FEATURES), np.float32)])
            high = np.concatenate([high, np.ones(len(EXTRA_FEATURES), np.float32)])
        #: size of the local part of an observation (what the actor reads)
        self.local_dim = int(low.shape[0])
        self.central_state = bool(central_state)
        if self.central_state:
            base_low, base_high = obs_bounds(config)
            low = np.concatenate([low, np.tile(base_low, self.n_robots), [0.0]]).astype(np.float32)
            high = np.concatenate([high, np.tile(base_high, self.n_robots), [1.0]]).astype(
                np.float32
            )
        self.obs_dim = int(low.shape[0])
        obs_space = spaces.Box(low, high, (self.obs_dim,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        super().__init__(self.num_swarms * self.n_robots, obs_space, act_space)
        self._seed_value: int | None = seed
        self._rngs: list[np.random.Generator] | None = None
        self._actions: NDArray[np.float64] | None = None
        self._names = self.core.term_names
        self._term_sums = {k: np.zeros((self.num_swarms, self.n_robots)) for k in self._names}

    # ------------------------------------------------------------------ seeding / reset
    def seed(self, seed: int | None = None) -> Sequence[None | int]:  # type: ignore[override]
        """Reseed the per-swarm Generators at the next :meth:`reset` (SB3 calls this)."""
        self._seed_value = seed
        self._rngs = None
        return [seed] * self.num_envs

    def _make_rngs(self) -> list[np.random.Generator]:
        ss = np.random.SeedSequence(self._seed_value)
        return [np.random.default_rng(child) for child in ss.spawn(self.num_swarms)]

    def reset(self) -> NDArray[np.float32]:
        """Reset every swarm; returns ``(B·N, obs_dim)`` observations."""
        if self._rngs is None:
            self._rngs = self._make_rngs()
        self.core.reset(self._rngs)
        for v in self._term_sums.values():
            v[:] = 0.0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._obs()

    def _obs(self) -> NDArray[np.float32]:
        obs = self.core.obs.reshape(self.num_envs, self.core.obs_dim)
        obs = augment_obs(obs) if self.extra_features else obs
        if self.central_state:
            state = np.repeat(self.core.state_vector(), self.n_robots, axis=0)
            obs = np.concatenate([obs, state], axis=1).astype(np.float32)
        return obs

    # ------------------------------------------------------------------ stepping
    def step_async(self, actions: NDArray[Any]) -> None:
        """Store the ``(B·N, 2)`` actions for :meth:`step_wait`."""
        self._actions = np.asarray(actions, dtype=np.float64).reshape(
            self.num_swarms, self.n_robots, 2
        )

    def step_wait(self) -> VecEnvStepReturn:
        """Step every swarm; truncated swarms are reset in the same call."""
        if self._actions is None:
            raise RuntimeError("step_async() must be called before step_wait()")
        core = self.core
        res = core.step(self._actions)
        self._actions = None
        B, N = self.num_swarms, self.n_robots
        obs = self._obs()
        for k in self._names:
            self._term_sums[k] += res.terms[k]
        rewards = res.reward.reshape(B * N).astype(np.float32)
        dones = np.repeat(res.truncated, N)
        infos: list[dict[str, Any]] = [{} for _ in range(B * N)]
        if res.truncated.any():
            done = np.nonzero(res.truncated)[0]
            inf = core.in_formation()
            se = core.spring_error()
            length = float(core.t[done[0]])
            for b in done.tolist():
                swarm_ok = bool(inf[b].all())
                for i in range(N):
                    k = b * N + i
                    infos[k]["terminal_observation"] = obs[k].copy()
                    infos[k]["TimeLimit.truncated"] = True
                    infos[k]["formation"] = {
                        "final_distance": float(core.curve_dist[b, i]),
                        "spring_error": float(se[b, i]),
                        "in_formation": bool(inf[b, i]),
                        "swarm_in_formation": swarm_ok,
                    }
                    infos[k]["reward_terms"] = {
                        t: float(self._term_sums[t][b, i]) / length for t in self._names
                    }
            for v in self._term_sums.values():
                v[done] = 0.0
            assert self._rngs is not None
            core.reset(self._rngs, done)
            obs = self._obs()
        return obs, rewards, dones, infos

    def close(self) -> None:
        """Nothing to release (no subprocesses, no window)."""

    # ------------------------------------------------------------------ attribute access
    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The adapter's attribute ``attr_name``, once per requested slot."""
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the adapter (all slots share one simulator)."""
        setattr(self, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a method of the adapter once, reported for every requested slot."""
        out = getattr(self, method_name)(*method_args, **method_kwargs)
        return [out for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """No slot is a Gymnasium env, so none is wrapped."""
        return [False for _ in self._indices(indices)]
