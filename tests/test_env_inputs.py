"""Bad input to the envs and the config is refused with a ValueError naming the problem."""

from __future__ import annotations

import numpy as np
import pytest

from formation_env.config import TaskConfig
from formation_env.core.sim import FormationCore
from formation_env.envs.gym_env import FormationEnv
from formation_env.envs.pettingzoo_env import FormationParallelEnv
from formation_env.envs.vector_env import FormationVectorEnv
from formation_env.shapes import Shape, get_shape

SMALL = {"shape": "circle", "n_robots": 3}


def _envs():
    return [
        FormationParallelEnv(**SMALL),
        FormationEnv(**SMALL),
        FormationVectorEnv(num_envs=2, **SMALL),
    ]


def test_numpy_integer_seeds_are_accepted_by_every_env_alike() -> None:
    for env in _envs():
        a, _ = env.reset(seed=np.int64(3))
        b, _ = env.reset(seed=3)
        if isinstance(a, dict):
            a, b = np.stack(list(a.values())), np.stack(list(b.values()))
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("seed", ["abc", 1.5, True, -1])
def test_bad_seeds_are_refused_by_every_env(seed) -> None:
    for env in _envs():
        with pytest.raises(ValueError, match="seed"):
            env.reset(seed=seed)


def test_vector_env_names_the_seed_problem() -> None:
    venv = FormationVectorEnv(num_envs=4, **SMALL)
    with pytest.raises(ValueError, match="seed must be None, a non-negative integer or a list"):
        venv.reset(seed="abc")
    with pytest.raises(ValueError, match="need 4 seeds"):
        venv.reset(seed=[1, 2, 3])


def test_unknown_reset_options_are_refused() -> None:
    for env in _envs()[1:]:
        env.reset(seed=0, options={})
        with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['bogus'\]"):
            env.reset(seed=0, options={"bogus": 1})
        with pytest.raises(ValueError, match="options must be a dict"):
            env.reset(seed=0, options=["reset_mask"])


def test_unknown_reset_options_warn_in_pettingzoo() -> None:
    # PettingZoo's conformance tests reset with an arbitrary key: a warning, not an error
    env = FormationParallelEnv(**SMALL)
    with pytest.warns(UserWarning, match=r"unknown reset option\(s\) \['bogus'\]"):
        env.reset(seed=0, options={"bogus": 1})
    with pytest.raises(ValueError, match="options must be a dict"):
        env.reset(seed=0, options=["reset_mask"])


def test_masked_reset_seeds_only_the_masked_sub_envs() -> None:
    venv = FormationVectorEnv(num_envs=3, **SMALL)
    venv.reset(seed=10)
    mask = np.array([False, True, False])
    venv.reset(seed=10, options={"reset_mask": mask})
    first_again, _ = venv.reset(options={"reset_mask": ~mask})  # next episodes of 0 and 2
    ref = FormationVectorEnv(num_envs=3, **SMALL)
    replay, _ = ref.reset(seed=10)
    for i in (0, 2):  # not reseeded: their second episode differs from their first
        assert not np.array_equal(first_again[i], replay[i])
    # sub-env 1 took the seed 10 + 1, exactly like a fresh env's sub-env 1
    again = FormationVectorEnv(num_envs=3, **SMALL)
    again.reset(seed=0)
    obs, _ = again.reset(seed=10, options={"reset_mask": mask})
    np.testing.assert_array_equal(obs[1], replay[1])


@pytest.mark.parametrize(
    "fill, match",
    [(1 + 2j, "real numbers"), ("0.5", "real numbers"), (None, "real numbers")],
)
def test_complex_string_or_none_actions_are_refused(fill, match) -> None:
    par = FormationParallelEnv(**SMALL)
    par.reset(seed=0)
    acts = {a: np.zeros(2) for a in par.agents}
    acts["robot_1"] = None if fill is None else np.full(2, fill)
    with pytest.raises(ValueError, match=f"action of robot_1 .*{match}"):
        par.step(acts)
    gym = FormationEnv(**SMALL)
    gym.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        gym.step(None if fill is None else np.full(6, fill))
    venv = FormationVectorEnv(num_envs=2, **SMALL)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        venv.step(None if fill is None else np.full((2, 6), fill))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sensing_radius": 0.149}, "sensing_radius .* at least 1.5"),
        ({"sensing_radius": 1e300}, "observation bounds"),
        ({"arena_half_size": 1e300}, "observation bounds"),
        ({"reward_weights": {"distance": 1e308}}, "overflow"),
        ({"dynamics": np.array(["point"])}, "dynamics"),
        ({"n_robots": 2, "spawn_positions": ((0.5, 0.5), (0.5, 0.5))}, "identical"),
    ],
)
def test_config_values_that_cannot_work_are_refused(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        TaskConfig.from_kwargs(**kwargs)


def test_sensing_radius_at_the_documented_minimum_is_accepted() -> None:
    assert TaskConfig.from_kwargs(d_des=0.1, sensing_radius=0.15).sensing_radius == 0.15


@pytest.mark.parametrize("n_robots, num_envs", [(10**9, 1), (1000, 10**8)])
def test_absurd_sizes_are_refused_by_a_memory_estimate(n_robots, num_envs) -> None:
    cfg = TaskConfig.from_kwargs(n_robots=n_robots, spawn_low=(-4, -4), spawn_high=(4, 4))
    with pytest.raises(ValueError, match="GiB"):
        FormationCore(cfg, num_envs)
    with pytest.raises(ValueError, match="GiB"):
        FormationVectorEnv(num_envs=num_envs, n_robots=n_robots)


def _offset_circle(dx: float, dy: float, r: float = 1.0) -> Shape:
    return Shape.from_efd(dx, dy, np.array([[r, 0.0, 0.0, r]]), name="moved")


@pytest.mark.parametrize(
    "shape, match",
    [
        (_offset_circle(100.0, 100.0), "outside the arena"),
        (_offset_circle(3.5, 0.0), "outside the arena"),
        (_offset_circle(0.0, 0.0, 1e6), "arena is only"),
        (_offset_circle(0.0, 0.0, 4.5), "arena is only"),
        (_offset_circle(0.0, 0.0, 1e-6), "below max"),
    ],
)
def test_shapes_the_task_cannot_form_are_refused(shape, match) -> None:
    with pytest.raises(ValueError, match=match):
        FormationParallelEnv(shape=shape)
    with pytest.raises(ValueError, match=match):
        FormationVectorEnv(num_envs=2, shape=shape)


def test_sampled_shapes_are_checked_at_reset() -> None:
    env = FormationParallelEnv(shape_sampler=lambda rng: _offset_circle(100.0, 0.0))
    with pytest.raises(ValueError, match="outside the arena"):
        env.reset(seed=0)


def test_a_shape_inside_the_arena_with_its_margin_is_accepted() -> None:
    FormationParallelEnv(shape=_offset_circle(2.8, 0.0), n_robots=2).reset(seed=0)
    FormationParallelEnv(
        shape=get_shape("star"), arena_half_size=1.4, spawn_low=(-1, -1), spawn_high=(1, 1)
    ).reset(seed=0)
