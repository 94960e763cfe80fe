"""One SB3 ``VecEnv`` over swarms of several sizes: training a shared policy on a mix of N.

Why: the observation is local (the robot's own pose relative to the curve, its two nearest
neighbours, the ring gaps to the robots ahead and behind), so a policy trained at one N
runs at any N; but the situations it meets depend on N (at N = 24 the even gap is a
quarter of the N = 6 one and the neighbours are always in sensing range). Training on a
mix shows it those situations. Each size is one
:class:`formation_env.training.vec_adapter.FormationSB3VecEnv`; this class lays their slots
end to end, so PPO still sees one flat list of robots sharing one policy.

Seeding: ``seed(s)`` gives part ``i`` the seed drawn from ``SeedSequence(s)``'s ``i``-th
child, so the whole mix is a deterministic function of ``s``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from formation_env.training.vec_adapter import FormationSB3VecEnv

__all__ = ["MixedSizeVecEnv", "split_swarms"]


def split_swarms(num_swarms: int, sizes: Sequence[int]) -> list[int]:
    """Swarms per size so that every size gets about the same number of robot slots.

    ``num_swarms`` swarms of the smallest size set the robot budget; a size of N robots
    then gets ``round(budget / N)`` swarms (at least 1). Why equal robots rather than
    equal swarms: PPO's samples are robot steps, so equal robots give each size an equal
    say in the gradient.

    Raises:
        ValueError: no sizes, a size below 1, or ``num_swarms`` below 1.
    """
    if not sizes or any(int(n) < 1 for n in sizes):
        raise ValueError(f"swarm sizes must be integers >= 1, got {list(sizes)}")
    if num_swarms < 1:
        raise ValueError(f"num_swarms must be >= 1, got {num_swarms}")
    budget = num_swarms * min(int(n) for n in sizes)
    return [max(1, round(budget / int(n))) for n in sizes]


class MixedSizeVecEnv(VecEnv):
    """The slots of several :class:`FormationSB3VecEnv` (one per swarm size), end to end.

    Args:
        parts: the adapters, all with the same observation and action spaces.
        seed: the seed of the mix (see module doc).

    Raises:
        ValueError: fewer than one part, or parts whose observation spaces differ.
    """

    def __init__(self, parts: Sequence[FormationSB3VecEnv], seed: int | None = None) -> None:
        if not parts:
            raise ValueError("MixedSizeVecEnv needs at least one part")
        first = parts[0]
        for p in parts[1:]:
            if p.observation_space != first.observation_space:
                raise ValueError(
                    f"parts of {first.n_robots} and {p.n_robots} robots have different "
                    f"observation spaces ({first.observation_space} vs {p.observation_space})"
                )
        self.parts = list(parts)
        self.local_dim = first.local_dim
        self._bounds = np.cumsum([0] + [p.num_envs for p in self.parts])
        super().__init__(int(self._bounds[-1]), first.observation_space, first.action_space)
        self.seed(seed)

    def seed(self, seed: int | None = None) -> Sequence[None | int]:  # type: ignore[override]
        """Reseed every part from one ``SeedSequence(seed)`` (applies at the next reset)."""
        children = np.random.SeedSequence(seed).spawn(len(self.parts))
        for part, child in zip(self.parts, children):
            part.seed(int(child.generate_state(1, dtype=np.uint32)[0]))
        return [seed] * self.num_envs

    def reset(self) -> NDArray[np.float32]:
        """Reset every part; ``(num_envs, obs_dim)``."""
        obs = [p.reset() for p in self.parts]
        self.reset_infos = [i for p in self.parts for i in p.reset_infos]
        return np.concatenate(obs, axis=0)

    def step_async(self, actions: NDArray[Any]) -> None:
        """Hand each part its slice of the actions."""
        a = np.asarray(actions)
        for k, part in enumerate(self.parts):
            part.step_async(a[self._bounds[k] : self._bounds[k + 1]])

    def step_wait(self) -> VecEnvStepReturn:
        """Step every part; concatenate their results."""
        out = [p.step_wait() for p in self.parts]
        obs = np.concatenate([o[0] for o in out], axis=0)
        rewards = np.concatenate([o[1] for o in out], axis=0)
        dones = np.concatenate([o[2] for o in out], axis=0)
        infos = [i for o in out for i in o[3]]
        return obs, rewards, dones, infos

    def close(self) -> None:
        """Close every part."""
        for p in self.parts:
            p.close()

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def _part_of(self, slot: int) -> FormationSB3VecEnv:
        return self.parts[int(np.searchsorted(self._bounds, slot, side="right")) - 1]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the part that holds each requested slot."""
        return [getattr(self._part_of(i), attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set the attribute on every part."""
        for p in self.parts:
            setattr(p, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call the method on the part of each requested slot."""
        return [
            getattr(self._part_of(i), method_name)(*method_args, **method_kwargs)
            for i in self._indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """No slot is a Gymnasium env, so none is wrapped."""
        return [False for _ in self._indices(indices)]
