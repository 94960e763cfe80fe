"""The robot-slot vector env (RLlib's batched route) replays the PettingZoo env exactly.

Slot ``b·N + i`` of :class:`RobotSlotVectorEnv` reset with ``seed=s`` must be robot ``i`` of
a PettingZoo env reset with ``seed=s + b``: same observations and rewards, bit for bit
(rewards as float32, RLlib's dtype), same truncation, and the NEXT_STEP autoreset RLlib's
env runners expect. Needs no Ray (the env is plain Gymnasium).
"""

from __future__ import annotations

import numpy as np
import pytest

import formation_env
from formation_env.training.robot_slots import RobotSlotVectorEnv, swarms_for_slots

TASKS = ["Star6-v2", "Ellipse5Chain-v2", "Moving-v2", "Star6-v1"]


def _pz_obs(env, obs):
    return np.stack([obs[a] for a in env.possible_agents])


@pytest.mark.parametrize("task", TASKS)
def test_slots_replay_the_pettingzoo_env(task):
    B, steps, length = 3, 47, 20  # two and a bit episodes: two autoresets
    slots = RobotSlotVectorEnv(num_swarms=B, task=task, max_cycles=length)
    N = slots.n_robots
    obs, infos = slots.reset(seed=7)
    assert infos == {} and obs.shape == (B * N, slots.single_observation_space.shape[0])
    envs = [formation_env.parallel_env(task=task, max_cycles=length) for _ in range(B)]
    ref = [_pz_obs(e, e.reset(seed=7 + b)[0]) for b, e in enumerate(envs)]
    np.testing.assert_array_equal(obs, np.concatenate(ref))
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(steps):
        act = rng.uniform(-1, 1, (B * N, 2)).astype(np.float32)
        obs, reward, terminated, truncated, infos = slots.step(act)
        assert not terminated.any() and infos == {}
        for b, env in enumerate(envs):
            rows = slice(b * N, (b + 1) * N)
            if not env.agents:  # NEXT_STEP: this step resets the swarm, reward 0
                ref_obs, ref_reward, ref_trunc = _pz_obs(env, env.reset()[0]), 0.0, False
                resets += 1
            else:
                acts = {a: act[b * N + i] for i, a in enumerate(env.possible_agents)}
                o, r, _, tr, _ = env.step(acts)
                ref_obs = _pz_obs(env, o)
                ref_reward = np.array([r[a] for a in env.possible_agents], np.float32)
                ref_trunc = np.array([tr[a] for a in env.possible_agents])
            np.testing.assert_array_equal(obs[rows], ref_obs)
            np.testing.assert_array_equal(reward[rows], ref_reward)
            np.testing.assert_array_equal(truncated[rows], ref_trunc)
    assert resets == 2 * B
    assert reward.dtype == np.float32 and obs.dtype == np.float32


def test_spaces_and_counts():
    env = RobotSlotVectorEnv(num_swarms=4, task="Ellipse5-v2")
    assert env.num_envs == 20 and env.num_swarms == 4 and env.n_robots == 5
    assert env.action_space.shape == (20, 2)
    assert env.metadata["autoreset_mode"].value == "NextStep"
    assert swarms_for_slots(30, 6) == 5


@pytest.mark.parametrize("slots", [0, 5, 13, 6.0, True, None])
def test_slot_counts_that_are_not_whole_swarms_are_refused(slots):
    with pytest.raises(ValueError, match="multiple of the 6 robots"):
        swarms_for_slots(slots, 6)


def test_actions_of_the_wrong_shape_are_refused():
    env = RobotSlotVectorEnv(num_swarms=2, task="Star6-v2")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(12, 2\)"):
        env.step(np.zeros((2, 12)))


def test_actions_outside_the_box_are_clipped_and_nan_is_refused():
    a = RobotSlotVectorEnv(num_swarms=2, task="Star6-v2")
    b = RobotSlotVectorEnv(num_swarms=2, task="Star6-v2")
    a.reset(seed=4)
    b.reset(seed=4)
    wild = np.random.default_rng(5).normal(0.0, 3.0, (12, 2))
    np.testing.assert_array_equal(a.step(wild)[0], b.step(np.clip(wild, -1, 1))[0])
    wild[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        a.step(wild)
