"""Task and shape inputs that used to give a quietly wrong task, or a numpy error, are refused
with a ValueError that names the problem and the numbers; every registered task and every
configuration of the formation study is still accepted."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

from formation_env.config import TaskConfig
from formation_env.envs.gym_env import FormationEnv
from formation_env.registration import GYM_IDS, PETTINGZOO_IDS, PRESETS, register_envs
from formation_env.shapes import Shape, ShapePool, get_shape
from formation_env.task.registry import BREATHING_SCHEDULE, SWITCH_SCHEDULE, V1_DEFAULTS

register_envs()


def _contour() -> np.ndarray:
    t = np.linspace(0.0, 2.0 * np.pi, 40, endpoint=False)
    return np.stack([1.2 * np.cos(t) + 0.3 * np.cos(3 * t), 0.7 * np.sin(t)], axis=-1)


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8", newline="")
    return path


# ---------------------------------------------------------------------- contour files
def test_contour_reader_keeps_the_first_row_and_names_a_bad_line(tmp_path: Path) -> None:
    pts = _contour()
    body = "\n".join(f"{x!r},{y!r}" for x, y in pts.tolist())
    want = Shape.from_points(pts)
    # a byte-order mark (Excel's "CSV UTF-8") and a header are read, not taken for data
    for name, text in [
        ("bom.csv", "\ufeff" + body),
        ("header.csv", "x,y\n" + body),
        ("bom_header.csv", '\ufeff"x","y"\r\n' + body.replace("\n", "\r\n")),
    ]:
        got = Shape.from_file(_write(tmp_path / name, text))
        np.testing.assert_allclose(got.coeffs, want.coeffs, atol=1e-12, err_msg=name)
        assert got.a0 == pytest.approx(want.a0, abs=1e-12)
    # a typo in the first row is an error with its line number, not a header to skip
    typo = body.replace("1.5,", "1.5x,", 1)  # the first row is (1.5, 0.0)
    with pytest.raises(ValueError, match=r"line 1 is not two numbers"):
        Shape.from_file(_write(tmp_path / "typo.csv", typo))
    with pytest.raises(ValueError, match=r"line 41 is not two numbers"):
        Shape.from_file(_write(tmp_path / "late.csv", body + "\nfoo,bar\n"))


# ---------------------------------------------------------------------- impossible tasks
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        # 200 robots evenly on the ellipse: 5.105 / 200 = 0.0255 apart
        (
            {"shape": "ellipse", "n_robots": 200, "spacing": "even"},
            r"0\.02553 apart .* below the 0\.05 .* at most 102 robots",
        ),
        # a chain of 199 links of 0.1 on a perimeter of 5.1
        (
            {"shape": "ellipse", "n_robots": 200, "spacing": "fixed"},
            r"chain of 200 robots with d_des = 0\.1 is 19\.9 long .* perimeter of 5\.105",
        ),
        # 19 links of 0.5 on the star's 7.97
        (
            {"shape": "star", "n_robots": 20, "spacing": "fixed", "d_des": 0.5},
            r"is 9\.5 long .* perimeter of 7\.971",
        ),
        # the breathing star fits 130 robots at scale 1 (159) but not at 0.7 (111)
        (
            {"n_robots": 130, "spacing": "even", "schedule": BREATHING_SCHEDULE},
            r"shape 'star', which the schedule shrinks to scale 0\.7, .* at most 111 robots",
        ),
        # the switching schedule's ellipse holds 102, its star and heart more
        (
            {"n_robots": 110, "spacing": "even", "schedule": SWITCH_SCHEDULE},
            r"shape 'ellipse' .* at most 102 robots",
        ),
    ],
)
def test_formations_that_can_never_succeed_are_refused(kwargs, match) -> None:
    kwargs = {"sensing_radius": 1.0, **kwargs}
    with pytest.raises(ValueError, match=match):
        TaskConfig.from_kwargs(**kwargs)
    # the same limits hold for a Shape object
    if "shape" in kwargs:
        with pytest.raises(ValueError, match=match):
            TaskConfig.from_kwargs(**{**kwargs, "shape": get_shape(kwargs["shape"])})


def test_every_registered_task_and_study_cell_is_accepted() -> None:
    from baselines.sweep import SweepArgs, _shapes, episode_length

    for env_id in GYM_IDS:
        gym.make(env_id).close()
    for _, kwargs in PETTINGZOO_IDS.values():
        TaskConfig.from_kwargs(**kwargs)
    args = SweepArgs()
    sizes = sorted({*args.sizes, *args.paper_sizes, *args.scaling_sizes})
    refused = []
    for name, shape in _shapes(args.n_random):
        for n in sizes:
            for spacing in args.spacings:
                for dynamics in args.dynamics:
                    kwargs = {**V1_DEFAULTS, "shape": shape, "n_robots": n, "spacing": spacing}
                    kwargs.update(dynamics=dynamics, max_cycles=episode_length(n))
                    try:
                        TaskConfig.from_kwargs(**kwargs)
                    except ValueError as exc:
                        refused.append((name, n, spacing, dynamics, str(exc)))
    assert refused == []
    assert len(PRESETS) == len(GYM_IDS)


# ---------------------------------------------------------------------- minor inputs
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_harmonics": 0}, r"n_harmonics must be an integer in 1\.\.12, got 0"),
        ({"n_harmonics": 13}, r"n_harmonics must be an integer in 1\.\.12, got 13"),
        ({"n_harmonics": 2.7}, r"n_harmonics must be an integer in 1\.\.12, got 2\.7"),
        ({"roughness": float("nan")}, r"roughness must be a number in \(0, 1\), got nan"),
        ({"roughness": 1.5}, r"roughness must be a number in \(0, 1\), got 1\.5"),
    ],
)
def test_shape_pool_refuses_bad_parameters_at_construction(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        ShapePool(4, seed=0, **kwargs)  # before any shape is drawn


def test_spawn_positions_closer_than_the_success_minimum_are_refused() -> None:
    with pytest.raises(ValueError, match=r"robots 1 and 2 are 0\.001 apart, closer than the 0\.03"):
        TaskConfig.from_kwargs(n_robots=3, spawn_positions=((1.0, 1.0), (0.0, 0.0), (0.001, 0.0)))
    # robots in contact but above the criterion's minimum may start so (collision tests)
    TaskConfig.from_kwargs(n_robots=2, spawn_positions=((0.0, 0.0), (0.04, 0.0)))


def test_a_schedule_and_a_shape_are_refused_together() -> None:
    with pytest.raises(ValueError, match=r"pass a shape or a schedule, not both.*'heart'"):
        TaskConfig.from_kwargs(shape="heart", spacing="even", schedule=SWITCH_SCHEDULE)
    # even the default's name, passed on purpose, would be ignored (the ellipse is first)
    with pytest.raises(ValueError, match="not both"):
        TaskConfig.from_kwargs(shape="star", spacing="even", schedule=SWITCH_SCHEDULE)
    # naming the schedule's first shape drops nothing (a task's kwargs plus a schedule)
    TaskConfig.from_kwargs(shape="ellipse", spacing="even", schedule=SWITCH_SCHEDULE)
    # and replacing the shape of a config with a schedule
    cfg = TaskConfig.from_kwargs(spacing="even", schedule=SWITCH_SCHEDULE)
    with pytest.raises(ValueError, match="not both"):
        cfg.replace(shape="heart")
    with pytest.raises(ValueError, match="not both"):
        gym.make("formation_env/Switch-v1", shape="heart")


def test_gym_env_refuses_a_step_after_truncation_but_autoresets() -> None:
    env = FormationEnv(shape="ellipse", n_robots=3, max_cycles=3)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, np.float32)
    for _ in range(2):
        assert not env.step(zero)[3]
    assert env.step(zero)[3]
    with pytest.raises(ResetNeeded, match="after the episode ended"):
        env.step(zero)
    env.reset(seed=1)
    env.step(zero)  # a reset starts a new episode
    check_env(FormationEnv(shape="ellipse", n_robots=3, max_cycles=3))
    # Gymnasium's autoreset wrapper and vector env reset before they step again
    wrapped = gym.wrappers.Autoreset(FormationEnv(shape="ellipse", n_robots=3, max_cycles=3))
    wrapped.reset(seed=0)
    for _ in range(8):
        wrapped.step(zero)
    vec = gym.vector.SyncVectorEnv(
        [lambda: FormationEnv(shape="ellipse", n_robots=3, max_cycles=3)] * 2
    )
    vec.reset(seed=0)
    for _ in range(8):
        vec.step(np.zeros((2, *zero.shape), np.float32))
    vec.close()


# ---------------------------------------------------------------------- found on review
@pytest.mark.parametrize("kind", ["complex", "bool"])
def test_complex_and_boolean_contours_are_refused_not_cast(kind, tmp_path: Path) -> None:
    pts = _contour()
    arr = pts * (1.0 + 0.5j) if kind == "complex" else pts > 0.1
    with pytest.raises(ValueError, match=r"points must be a numeric array of real numbers"):
        Shape.from_points(arr)
    np.save(tmp_path / "c.npy", arr)
    with pytest.raises(ValueError, match=r"real numbers"):
        Shape.from_file(tmp_path / "c.npy")


def test_efd_constants_must_be_single_numbers() -> None:
    single = r"a0 must be a single number, got an array of shape \(2,\)"
    with pytest.raises(ValueError, match=single):
        Shape.from_efd(np.array([0.0, 1.0]), 0.0, np.array([[1.0, 0.0, 0.0, 1.0]]))
    with pytest.raises(ValueError, match=r"c0 must be a single number"):
        Shape.from_efd(0.0, [0.0], np.array([[1.0, 0.0, 0.0, 1.0]]))


@pytest.mark.parametrize("tol", ["1e-6", None, True])
def test_harmonic_tol_must_be_a_number(tol) -> None:
    with pytest.raises(ValueError, match="harmonic_tol must be a finite number >= 0"):
        Shape.from_points(_contour(), harmonic_tol=tol)
