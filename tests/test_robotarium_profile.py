"""The Robotarium profile: rps's numbers, and tasks that fit its arena.

Why: the profile writes rps's constants out (the library does not depend on rps), so a
test must hold them to rps itself; and a task under the profile must be one the
Robotarium can run: the shape inside the arena, 6 and 12 robots of 0.11 m on the star
and the ellipse, the robots' limits and clock.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_env.robotarium import (
    ROBOTARIUM,
    RobotariumProfile,
    initial_poses,
    robotarium_task_config,
)


def _rps_abc():
    """An rps Robotarium object (headless), whose attributes the profile cites."""
    pytest.importorskip("cvxopt")
    robotarium = pytest.importorskip("rps.robotarium")
    return robotarium.Robotarium(
        number_of_robots=1, show_figure=False, initial_conditions=np.zeros((3, 1))
    )


@pytest.mark.robotarium
def test_profile_numbers_equal_rps() -> None:
    r = _rps_abc()
    p = ROBOTARIUM
    assert list(p.boundaries) == list(r.boundaries)
    assert p.time_step == r.time_step
    assert p.robot_diameter == r.robot_diameter
    assert p.robot_radius == r.robot_radius
    assert p.wheel_radius == r.wheel_radius
    assert p.base_length == r.base_length
    assert p.max_linear_velocity == r.max_linear_velocity
    assert p.max_angular_velocity == r.max_angular_velocity
    assert p.max_wheel_velocity == r.max_wheel_velocity


@pytest.mark.robotarium
def test_the_profile_read_from_rps_is_the_written_one() -> None:
    _rps_abc()  # skips without rps
    assert RobotariumProfile.from_rps() == ROBOTARIUM


@pytest.mark.robotarium
def test_at_most_the_robots_rps_accepts() -> None:
    pytest.importorskip("cvxopt")
    robotarium = pytest.importorskip("rps.robotarium")
    with pytest.raises(AssertionError):
        robotarium.Robotarium(number_of_robots=ROBOTARIUM.max_robots + 1, show_figure=False)


@pytest.mark.parametrize("task", ["Star6-v2", "Ellipse5-v2", "star6chain_v2", "ellipse5chain_v2"])
@pytest.mark.parametrize("n", [6, 12])
def test_task_fits_the_arena(task: str, n: int) -> None:
    config = robotarium_task_config(task, n)
    p = ROBOTARIUM
    assert config.n_robots == n
    assert config.dt == p.time_step
    assert config.limits.v_max == p.max_linear_velocity
    assert config.limits.w_max == p.max_angular_velocity
    assert config.limits.radius == p.robot_radius
    assert config.arena_half_size == 1.0  # the square inscribed in 3.2 x 2
    curve = config.shape.sample(4096)
    assert np.max(np.abs(curve)) <= config.arena_half_size - p.margin + 1e-9
    assert math.isclose(np.max(np.abs(curve)), config.arena_half_size - p.margin, rel_tol=1e-3)
    # robots at the desired gap keep clear of each other and of rps's barrier distance
    gap = config.shape.perimeter / n if config.spacing == "even" else config.d_des
    assert gap >= config.d_des > 0.12 + 0.05
    # the springs' cut-off (the sensing radius) lies below an even gap: no phase-1 pull
    # from neighbours spread on the curve
    assert config.sensing_radius == 1.5 * config.d_des
    if config.spacing == "even":
        assert config.sensing_radius < gap
    x0 = initial_poses(config, seed=1)
    assert x0.shape == (3, n)
    xmin, ymin, w, h = p.boundaries
    assert np.all((x0[0] > xmin) & (x0[0] < xmin + w) & (x0[1] > ymin) & (x0[1] < ymin + h))
    d = np.hypot(*(x0[:2, :, None] - x0[:2, None, :])) + np.eye(n) * 9
    assert d.min() >= p.start_separation


@pytest.mark.parametrize(
    ("task", "n", "needle"),
    [
        ("Switch-v2", 6, "moving or switching"),
        ("RandomShape-v2", 6, "new shape every episode"),
        ("star6_point", 6, "point robots"),
        ("Star6-v2", 0, "1..50"),
        ("Star6-v2", 51, "1..50"),
        ("NoSuchTask-v9", 6, "unknown"),
    ],
)
def test_refused_tasks(task: str, n: int, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        robotarium_task_config(task, n)


def test_initial_poses_are_seeded() -> None:
    config = robotarium_task_config("Star6-v2", 12)
    np.testing.assert_array_equal(initial_poses(config, 4), initial_poses(config, 4))
    assert not np.array_equal(initial_poses(config, 4), initial_poses(config, 5))
