"""SuperSuit's PettingZoo → SB3 route, with its pitfalls under SB3 2.x / SuperSuit 3.11 fixed.

Users will try the textbook recipe::

    venv = ss.pettingzoo_env_to_vec_env_v1(parallel_env)
    venv = ss.concat_vec_envs_v1(venv, k, base_class="stable_baselines3")
    PPO("MlpPolicy", venv, seed=0)

Measured with SB3 2.9 and SuperSuit 3.11, that recipe has three problems:

1. ``PPO(seed=...)`` crashes: SB3 calls ``venv.seed(seed)``, which SuperSuit's
   ``SB3VecEnvWrapper`` forwards to ``ConcatVecEnv``, which has no ``seed``.
2. Unseeded copies are identical: ``concat_vec_envs_v1`` clones the env with cloudpickle,
   so every copy carries the same Generator state and plays the same episodes.
3. Time-limit truncation arrives as a plain ``done`` without
   ``info["TimeLimit.truncated"]``, so PPO treats the 800th step as terminal and never
   bootstraps there (formation never terminates; every episode end is a truncation).

:class:`SuperSuitSB3VecEnv` wraps the *gymnasium*-base ``ConcatVecEnv`` directly (not
SuperSuit's SB3 wrapper) and fixes all three: ``seed`` is stored and applied at the next
reset as ``seed + copy`` (SuperSuit's own convention), a reset without a seed draws a
fresh seed from a Generator so copies always differ, and truncations carry
``TimeLimit.truncated``. Use :func:`make_supersuit_vec_env`.

This route is slow (one Python env per copy, dict packing per step); the fast path is
:class:`formation_env.training.vec_adapter.FormationSB3VecEnv`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvStepReturn,
)

__all__ = ["SuperSuitSB3VecEnv", "make_supersuit_vec_env"]


class SuperSuitSB3VecEnv(VecEnv):
    """An SB3 ``VecEnv`` over SuperSuit's gymnasium-base ``ConcatVecEnv`` (see module doc).

    Args:
        venv: ``concat_vec_envs_v1(pettingzoo_env_to_vec_env_v1(env), k)`` with the
            default ``base_class="gymnasium"``.
        seed: seed applied at the first reset (``None``: drawn from OS entropy).
    """

    def __init__(self, venv: Any, seed: int | None = None) -> None:
        self.venv = venv
        self.render_mode = getattr(venv, "render_mode", None)
        super().__init__(venv.num_envs, venv.observation_space, venv.action_space)
        self._next_seed: int | None = seed
        self._actions: NDArray[Any] | None = None

    def seed(self, seed: int | None = None) -> Sequence[None | int]:  # type: ignore[override]
        """Store ``seed``; the next :meth:`reset` seeds copy ``j`` with ``seed + j``."""
        self._next_seed = seed
        return [seed] * self.num_envs

    def reset(self) -> NDArray[Any]:
        """Reset all copies, always with a seed so that no two copies are identical."""
        seed = self._next_seed
        if seed is None:
            # fresh entropy, spread over the copies by ConcatVecEnv (seed + j)
            seed = int(np.random.default_rng().integers(0, 2**31 - 1))
        self._next_seed = None
        obs, infos = self.venv.reset(seed=seed)
        self.reset_infos = list(infos)
        return obs

    def step_async(self, actions: NDArray[Any]) -> None:
        """Store the actions."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step; mark pure truncations with ``TimeLimit.truncated`` so PPO bootstraps."""
        obs, rewards, terms, truncs, infos = self.venv.step(self._actions)
        terms = np.asarray(terms, dtype=bool)
        truncs = np.asarray(truncs, dtype=bool)
        dones = terms | truncs
        infos = [dict(i) for i in infos]
        for k in np.nonzero(truncs & ~terms)[0].tolist():
            infos[k]["TimeLimit.truncated"] = True
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        """Close the copies."""
        self.venv.close()

    def _n(self, indices: VecEnvIndices) -> int:
        if indices is None:
            return self.num_envs
        return 1 if isinstance(indices, int) else len(list(indices))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """An attribute of the wrapper (or of the concatenated env), per requested slot."""
        owner = self if hasattr(self, attr_name) else self.venv
        value = getattr(owner, attr_name)
        return [value] * self._n(indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute on the wrapper."""
        setattr(self, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a method of the concatenated env."""
        out = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [out] * self._n(indices)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """PettingZoo copies are never Gymnasium-wrapped."""
        return [False] * self._n(indices)


def make_supersuit_vec_env(
    parallel_env: Any, num_copies: int = 1, seed: int | None = None
) -> SuperSuitSB3VecEnv:
    """The SuperSuit route: every agent of ``num_copies`` copies of ``parallel_env`` is a slot.

    Args:
        parallel_env: a PettingZoo ``ParallelEnv`` (e.g. ``formation_env.parallel_env()``).
        num_copies: number of env copies concatenated (``num_envs = copies × agents``).
        seed: seed of the first reset (copy j gets ``seed + j``).
    """
    import supersuit as ss

    venv = ss.pettingzoo_env_to_vec_env_v1(parallel_env)
    venv = ss.concat_vec_envs_v1(venv, num_copies, num_cpus=0, base_class="gymnasium")
    return SuperSuitSB3VecEnv(venv, seed=seed)
