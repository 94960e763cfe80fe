"""A task is the same task however it is built: its id, its keywords, any env API.

What a keyword build leaves unset is the default of the task it describes: a formation task
(``spacing`` set) gets the formation reward weights and episode length
(``formation_env.config.default_reward_weights`` / ``default_max_cycles``), as its id does;
a partial ``reward_weights`` changes only the terms it names.
"""

from __future__ import annotations

import gymnasium as gym
import pytest

import formation_env
from formation_env.config import (
    FORMATION_MAX_CYCLES,
    FORMATION_REWARD_WEIGHTS,
    V0_MAX_CYCLES,
    RewardWeights,
    TaskConfig,
)
from formation_env.task.registry import TASKS

_STATIC_V1 = [
    t
    for t in TASKS.values()
    if t.version == 1 and "schedule" not in t.env_kwargs and "shape_sampler" not in t.env_kwargs
]


@pytest.mark.parametrize("task", _STATIC_V1, ids=lambda t: t.name)
def test_an_id_and_its_keyword_twin_build_equal_configs(task):
    """The keywords a user would write (shape, N, dynamics, spacing and what the task sets
    beyond the formation defaults) give the id's config."""
    kw = dict(task.env_kwargs)
    if kw.get("max_cycles") == FORMATION_MAX_CYCLES:
        del kw["max_cycles"]
    if kw.get("reward_weights") == dict(FORMATION_REWARD_WEIGHTS):
        del kw["reward_weights"]
    assert TaskConfig.from_kwargs(**kw) == TaskConfig.from_kwargs(**task.env_kwargs)


@pytest.mark.parametrize("spacing", ["even", "fixed"])
def test_a_keyword_spacing_gets_that_tasks_reward_and_episode_length(spacing):
    twin = TaskConfig.from_kwargs(shape="star", n_robots=6, spacing=spacing)
    assert twin.rewards == RewardWeights(**FORMATION_REWARD_WEIGHTS)
    assert twin.max_cycles == FORMATION_MAX_CYCLES
    assert TaskConfig(spacing=spacing) == twin  # the dataclass itself agrees
    penv = formation_env.parallel_env(shape="star", n_robots=6, spacing=spacing)
    assert penv.config == twin
    v0 = TaskConfig.from_kwargs(shape="star", n_robots=6)
    assert v0.rewards == RewardWeights() and v0.max_cycles == V0_MAX_CYCLES


def test_a_partial_reward_weights_keeps_the_tasks_other_weights():
    want = RewardWeights(**{**FORMATION_REWARD_WEIGHTS, "distance": 2.0})
    env = gym.make("formation_env/Star6-v1", reward_weights={"distance": 2.0})
    assert env.unwrapped.config.rewards == want  # spacing stays on, spring stays off
    env.close()
    venv = gym.make_vec("formation_env/Star6-v1", num_envs=2, reward_weights={"distance": 2.0})
    assert venv.unwrapped.config.rewards == want
    venv.close()
    kw = TaskConfig.from_kwargs(shape="star", spacing="fixed", reward_weights={"collision": 3})
    assert kw.rewards == RewardWeights(**{**FORMATION_REWARD_WEIGHTS, "collision": 3.0})
    # over an explicit config, the mapping changes that config's weights only
    base = TaskConfig(rewards=RewardWeights(effort=0.5))
    over = TaskConfig.from_kwargs(config=base, reward_weights={"spring": 0.0})
    assert over.rewards == RewardWeights(effort=0.5, spring=0.0)


@pytest.mark.parametrize("bad", [{"distanse": 1.0}, {"spacing": 1.0, "speed": 2.0}])
def test_an_unknown_reward_term_is_refused(bad):
    with pytest.raises(ValueError, match="unknown rewards field"):
        gym.make("formation_env/Star6-v1", reward_weights=bad)
    with pytest.raises(ValueError, match="unknown rewards field"):
        TaskConfig(spacing="even", rewards=bad)
