"""A task is the same task however it is built: its id, its keywords, any env API.

What a keyword build leaves unset is the default of the task it describes: a formation task
(``spacing`` set) gets the newest formation version's (v2) reward weights and episode
length (``formation_env.config.default_reward_weights`` / ``default_max_cycles``), as its
v2 id does; ``formation_v1`` builds give the v1 ids' tasks; a partial ``reward_weights``
changes only the terms it names.
"""

from __future__ import annotations

import gymnasium as gym
import pytest

import formation_env
from formation_env import formation_v1, formation_v2
from formation_env.config import (
    FORMATION_REWARD_WEIGHTS,
    V0_MAX_CYCLES,
    V1_REWARD_WEIGHTS,
    RewardWeights,
    TaskConfig,
    task_max_cycles,
)
from formation_env.task.registry import TASKS, V1_DEFAULTS, V2_DEFAULTS


def _static(version: int) -> list:
    return [
        t
        for t in TASKS.values()
        if t.version == version
        and "schedule" not in t.env_kwargs
        and "shape_sampler" not in t.env_kwargs
    ]


def _user_keywords(task, defaults) -> dict:
    """What a user writes for ``task``: its keywords less what its version sets anyway."""
    kw = dict(task.env_kwargs)
    for key, value in defaults.items():
        if key != "spacing" and kw.get(key) == value:
            del kw[key]
    return kw


@pytest.mark.parametrize("task", _static(2), ids=lambda t: t.name)
def test_a_v2_id_and_its_keyword_twin_build_equal_configs(task):
    """The keywords a user would write (shape, N, dynamics, spacing) give the v2 id's
    config: a keyword-built formation is the newest version's task."""
    kw = _user_keywords(task, V2_DEFAULTS)
    want = TaskConfig.from_kwargs(**task.env_kwargs)
    bare = {k: v for k, v in kw.items() if k != "max_cycles"}
    if kw.get("max_cycles") == TaskConfig.from_kwargs(**bare).max_cycles:
        kw = bare  # the task's own default episode length need not be written
    assert TaskConfig.from_kwargs(**kw) == want
    assert formation_env.parallel_env(**kw).config == want
    assert formation_v2.parallel_env(**kw).config == want
    env = gym.make(task.full_id)
    assert env.unwrapped.config == want
    env.close()
    from formation_env.envs.gym_env import FormationEnv
    from formation_env.envs.vector_env import FormationVectorEnv

    assert FormationEnv(**kw).config == want
    assert FormationVectorEnv(num_envs=2, **kw).config == want
    venv = gym.make_vec(task.full_id, num_envs=2, vectorization_mode="vector_entry_point")
    assert venv.unwrapped.config == want
    venv.close()


@pytest.mark.parametrize("task", _static(1), ids=lambda t: t.name)
def test_a_v1_id_and_its_formation_v1_twin_build_equal_configs(task):
    kw = _user_keywords(task, V1_DEFAULTS)
    want = TaskConfig.from_kwargs(**task.env_kwargs)
    assert formation_v1.parallel_env(**kw).config == want
    assert want.rewards == RewardWeights(**V1_REWARD_WEIGHTS)


def v2_id(spacing: str) -> str:
    return "Star6-v2" if spacing == "even" else "Star6Chain-v2"


@pytest.mark.parametrize("spacing", ["even", "fixed"])
def test_a_keyword_spacing_gets_that_tasks_reward_and_episode_length(spacing):
    twin = TaskConfig.from_kwargs(shape="star", n_robots=6, spacing=spacing)
    assert twin.rewards == RewardWeights(**FORMATION_REWARD_WEIGHTS)
    assert twin.max_cycles == task_max_cycles(twin)  # the length model's, as the v2 id
    v2 = TaskConfig.from_kwargs(task=v2_id(spacing))
    assert twin == v2
    # the length follows the task's fields: more robots on an even ring take longer
    more = TaskConfig.from_kwargs(task=v2_id(spacing), n_robots=24)
    assert more.max_cycles == task_max_cycles(more)
    if spacing == "even":
        assert more.max_cycles > v2.max_cycles
    assert TaskConfig(spacing=spacing) == twin  # the dataclass itself agrees
    penv = formation_env.parallel_env(shape="star", n_robots=6, spacing=spacing)
    assert penv.config == twin
    v0 = TaskConfig.from_kwargs(shape="star", n_robots=6)
    assert v0.rewards == RewardWeights() and v0.max_cycles == V0_MAX_CYCLES


@pytest.mark.parametrize(
    ("env_id", "weights"),
    [
        ("formation_env/Star6-v1", V1_REWARD_WEIGHTS),
        ("formation_env/Star6-v2", FORMATION_REWARD_WEIGHTS),
    ],
)
def test_a_partial_reward_weights_keeps_the_tasks_other_weights(env_id, weights):
    want = RewardWeights(**{**weights, "distance": 2.0})
    env = gym.make(env_id, reward_weights={"distance": 2.0})
    assert env.unwrapped.config.rewards == want  # the task's other weights stay
    env.close()
    venv = gym.make_vec(env_id, num_envs=2, reward_weights={"distance": 2.0})
    assert venv.unwrapped.config.rewards == want
    venv.close()
    penv = formation_v1.parallel_env(reward_weights={"distance": 2.0})
    assert penv.config.rewards == RewardWeights(**{**V1_REWARD_WEIGHTS, "distance": 2.0})


def test_a_partial_reward_weights_over_keywords_keeps_the_other_weights():
    kw = TaskConfig.from_kwargs(shape="star", spacing="fixed", reward_weights={"collision": 5})
    assert kw.rewards == RewardWeights(**{**FORMATION_REWARD_WEIGHTS, "collision": 5.0})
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


@pytest.mark.parametrize("task", [t for t in TASKS.values() if t.gym_id], ids=lambda t: t.gym_id)
def test_the_task_value_is_what_every_env_builds(task):
    """``make_task(id)`` holds the config, observation layout, reward specification,
    criterion, length and tags that the PettingZoo and Gymnasium envs of the id use."""
    from formation_env.core.layout import obs_dim
    from formation_env.envs.pettingzoo_env import FormationParallelEnv
    from formation_env.rewards import info_key
    from formation_env.task import make_task

    value = make_task(task.gym_id)
    assert value.name == task.name and value.tags == task.tags
    penv = FormationParallelEnv(task=task.name)
    assert penv.config == value.config
    assert value.criterion == penv.core.criterion
    assert value.max_cycles == penv.config.max_cycles
    assert tuple(value.reward) == penv.core.term_names
    assert dict(value.reward) == {k: penv.config.rewards.as_dict()[k] for k in value.reward}
    assert penv.observation_space(penv.possible_agents[0]).shape == (obs_dim(value.config),)
    from formation_env.core.layout import obs_fields

    assert value.observation_fields == tuple(f.name for f in obs_fields(penv.config))
    _, infos = penv.reset(seed=0)
    info = infos[penv.possible_agents[0]]
    assert {info_key(k) for k in value.reward} <= set(info)
    env = gym.make(task.full_id)
    assert env.unwrapped.config == value.config
    env.close()


def test_a_task_argument_is_checked():
    from formation_env.task import make_task

    with pytest.raises(ValueError, match="unknown task 'Star9-v2'"):
        TaskConfig.from_kwargs(task="Star9-v2")
    with pytest.raises(ValueError, match="pass only one of 'task' and 'config'"):
        TaskConfig.from_kwargs(task="Star6-v2", config=TaskConfig())
    with pytest.raises(ValueError, match="unknown task"):
        make_task("nope")
    with pytest.raises(ValueError, match="n_robots must be an integer"):
        make_task("Star6-v2", n_robots=0)
    with pytest.raises(ValueError, match="unknown task"):
        gym.make("formation_env/Star6-v2", task="nope")


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--env-threads", "0"], "--env-threads must be an integer >= 1"),
        (["--w-proximity", "nan"], "--w-proximity must be a finite number >= 0"),
        (["--w-spacing", "1", "--task", "Star6-v0"], "--w-spacing needs a task with a spacing"),
    ],
)
def test_bad_training_flags_are_one_line_and_exit_2(flags, message, capsys):
    pytest.importorskip("stable_baselines3")
    from formation_env.cli import main

    assert main(["train", *flags]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and err.count("\n") == 1
