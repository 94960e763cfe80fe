"""B swarms × N robots as a Gymnasium ``VectorEnv`` of ``B·N`` single-robot slots.

Why: RLlib's multi-agent route (``ParallelPettingZooEnv``, one agent per robot) keeps a
Python episode object per agent and per env and moves every robot's step through
dictionaries; on one machine that bookkeeping, not the simulator, sets RLlib's speed
(about 1k robot-steps/s against SB3's ~50k). Parameter sharing needs none of it: one
policy acts for every robot on its local observation. So this env shows RLlib's
single-agent env runners a vector of ``B·N`` slots, slot ``b·N + i`` being robot ``i`` of
swarm ``b`` (the SB3 adapter's layout, :mod:`formation_env.training.vec_adapter`), stepped
by the batched core in one fused call. RLlib builds it through its ``VECTOR_ENTRY_POINT``
vectorisation mode (the creator returns the vector env itself; see
:mod:`formation_env.training.rllib_env`).

What a slot sees and gets, per step:

- observation: the robot's local observation ``(obs_dim,)``, as in the PettingZoo env
  (what a policy derives from it, such as the recipe's fine distance features and its
  normalisation, is the policy's: :mod:`formation_env.training.rllib_module`);
- action: ``Box(-1, 1, (2,))``, the robot's normalised command; a sampled action outside
  the box is clipped to it here, in one call for the batch (what RLlib's
  ``clip_actions`` connector does slot by slot in Python, which the recipe turns off);
- reward: the robot's own reward, the task's (the PettingZoo env's ``rewards[agent]``);
- ``terminated`` is always False (formation is a maintenance task) and ``truncated`` is
  True for all N slots of a swarm at its ``max_cycles``;
- infos: none (``{}``). The harness (:mod:`formation_env.baselines.evaluate`) measures the
  policy; per-slot info dicts would cost RLlib a Python dict per robot and step.

Autoreset follows Gymnasium's ``NEXT_STEP`` mode, the one RLlib's env runners expect: the
step after a swarm truncates resets it (its slots' actions are ignored) and returns the new
episode's first observations with reward 0.

Seeding: ``reset(seed=s)`` gives swarm ``b`` the seed ``s + b``, so swarm ``b`` replays the
PettingZoo env reset with ``seed=s + b`` step for step (``tests/test_rllib_slots.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from formation_env.core.layout import obs_bounds
from formation_env.envs.vector_env import FormationVectorEnv

__all__ = ["RobotSlotVectorEnv", "swarms_for_slots"]


def swarms_for_slots(num_slots: int, n_robots: int) -> int:
    """The number of swarms ``B`` whose robots fill ``num_slots`` slots exactly.

    Raises:
        ValueError: ``num_slots`` is not a positive multiple of ``n_robots``.
    """
    if (
        isinstance(num_slots, bool)
        or not isinstance(num_slots, (int, np.integer))
        or num_slots < n_robots
        or num_slots % n_robots
    ):
        raise ValueError(
            f"the number of robot slots must be a positive multiple of the {n_robots} robots "
            f"of a swarm, got {num_slots!r}"
        )
    return int(num_slots) // n_robots


class RobotSlotVectorEnv(VectorEnv):
    """``B`` swarms of ``N`` robots as ``B·N`` single-robot slots (see module doc).

    Args:
        num_swarms: B ≥ 1.
        **task_kwargs: the task (``task="Star6-v2"``) and any keyword of the PettingZoo env
            that overrides it (``max_cycles``, ``reward_weights`` ...).

    Attributes:
        swarms: the underlying :class:`~formation_env.envs.vector_env.FormationVectorEnv`
            (``NEXT_STEP`` autoreset), one sub-env per swarm.
    """

    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_swarms: int = 1, **task_kwargs: Any) -> None:
        self.swarms = FormationVectorEnv(
            num_envs=num_swarms, autoreset_mode=AutoresetMode.NEXT_STEP, **task_kwargs
        )
        config = self.swarms.config
        self.num_swarms = self.swarms.num_envs
        self.n_robots = config.n_robots
        self.num_envs = self.num_swarms * self.n_robots
        low, high = obs_bounds(config)
        self.single_observation_space = spaces.Box(low, high, low.shape, np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        #: swarms that truncated at the last step (this step resets them: reward 0)
        self._resetting = np.zeros(self.num_swarms, dtype=bool)

    @property
    def config(self) -> Any:
        """The task configuration shared by every swarm."""
        return self.swarms.config

    def _slots(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        # obs: (B, N·obs_dim) -> (B·N, obs_dim)
        return obs.reshape(self.num_envs, -1)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every swarm; ``seed`` as :class:`FormationVectorEnv` takes it (per swarm)."""
        obs, _ = self.swarms.reset(seed=seed, options=options)
        self._resetting[:] = False
        return self._slots(obs), {}

    def step(
        self, actions: Any
    ) -> tuple[
        NDArray[np.float32],
        NDArray[np.float32],
        NDArray[np.bool_],
        NDArray[np.bool_],
        dict[str, Any],
    ]:
        """Step every swarm on ``(B·N, 2)`` actions; per-robot rewards ``(B·N,)``."""
        act = np.asarray(actions, dtype=np.float64)
        if act.shape != (self.num_envs, 2):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, 2) (one row per robot slot), "
                f"got {act.shape}"
            )
        B, N = self.num_swarms, self.n_robots
        act = np.clip(act, -1.0, 1.0)  # NaN is kept, and refused by the env
        obs, _, _, truncated, _ = self.swarms.step(act.reshape(B, 2 * N))
        # robot rewards (B, N); a swarm being reset this step earns nothing
        reward = np.where(self._resetting[:, None], 0.0, self.swarms.core.reward)
        self._resetting = truncated.copy()
        slots_truncated = np.repeat(truncated, N)
        return (
            self._slots(obs),
            reward.reshape(B * N).astype(np.float32),
            np.zeros(B * N, dtype=bool),
            slots_truncated,
            {},
        )

    def close_extras(self, **kwargs: Any) -> None:
        """Close the swarms' vector env."""
        swarms = getattr(self, "swarms", None)
        if swarms is not None:
            swarms.close()
