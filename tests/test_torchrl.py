"""TorchRL reads the environments as they are: the PettingZoo env and the Gymnasium ids."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

pytest.importorskip("torchrl")
torch = pytest.importorskip("torch")

from torchrl.envs import GymEnv, PettingZooWrapper  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import formation_env  # noqa: E402
from formation_env.rewards import TERM_INFO_KEYS  # noqa: E402

N_ROBOTS = 3

pytestmark = pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested:UserWarning")


def _wrapped(**kwargs) -> PettingZooWrapper:
    env = formation_env.parallel_env(n_robots=N_ROBOTS, shape="ellipse", max_cycles=6, **kwargs)
    return PettingZooWrapper(env=env, use_mask=False, categorical_actions=False, seed=0)


_FORMATION_INFO = {"formed", "formed_seconds", "success", "min_pair_distance"}


@pytest.mark.parametrize(
    ("kwargs", "extra"),
    [
        ({}, set()),
        (
            {"spacing": "even"},
            {"reward_spacing", "reward_spacing_precision", "gap_error", "spacing_error"},
        ),
    ],
    ids=["v0", "v2"],
)
def test_pettingzoo_wrapper_passes_check_env_specs(kwargs, extra):
    env = _wrapped(**kwargs)
    # TorchRL groups agents by name prefix: robot_0 … robot_2 form the group "robot"
    assert env.group_map == {"robot": [f"robot_{i}" for i in range(N_ROBOTS)]}
    check_env_specs(env, seed=0)
    info_keys = set(env.observation_spec["robot", "info"].keys())
    base = {*TERM_INFO_KEYS, "distance_to_curve", "spring_error", "in_formation"}
    assert info_keys == base | _FORMATION_INFO | extra


def test_pettingzoo_wrapper_rollout_crosses_an_episode_end():
    env = _wrapped()
    td = env.rollout(10, break_when_any_done=False)  # max_cycles=6: one reset inside
    assert td.batch_size == torch.Size([10])
    assert td["robot", "observation"].shape == (10, N_ROBOTS, formation_env.core.OBS_DIM)
    assert td["next", "robot", "reward"].shape == (10, N_ROBOTS, 1)
    assert td["next", "robot", "info", "reward_distance"].shape == (10, N_ROBOTS)
    assert bool(td["next", "done"][5].all()) and not bool(td["next", "done"][4].any())
    assert bool((td["next", "robot", "info", "reward_distance"] <= 0).all())


def test_gym_env_constructs_a_registered_id():
    """TorchRL's GymEnv passes ``frameskip`` and drops it on a TypeError."""
    env = GymEnv("formation_env/Ellipse5-v0")
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    assert td["next", "observation"].shape == (3, 5 * formation_env.core.OBS_DIM)
