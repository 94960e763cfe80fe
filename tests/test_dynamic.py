"""Dynamic formations: the IP seen through a moving frame, the schedule, the core on a
switching and a moving target, the reference policy on Switch-v1, Moving-v1 and
Breathing-v1, and a static schedule as the static v1 task."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, parallel_seed_test, render_test, seed_test

from formation_env.baselines.dynamic import dynamic_metrics, run_dynamic
from formation_env.config import TaskConfig
from formation_env.control import ControllerParams, controller_step, init_controller_state
from formation_env.core import FormationCore
from formation_env.core.layout import OBS_INDEX, obs_dim
from formation_env.shapes import Shape, get_shape
from formation_env.task import registry
from formation_env.task.schedule import FormationSchedule, FramedShape, FrameMotion
from tests.reference_core import make_core

POSE = {"center": (0.4, -0.3), "angle": 0.7, "scale": 1.3}
DYNAMIC = ("switch_v1", "moving_v1", "breathing_v1")
DYNAMIC_IDS = [registry.get_task(t).full_id for t in DYNAMIC]


def _config(task: str, **changes) -> TaskConfig:
    return TaskConfig.from_kwargs(**{**registry.get_task(task).env_kwargs, **changes})


def _run(core: FormationCore, steps: int, seed: int = 0) -> list[tuple[np.ndarray, ...]]:
    """Random actions from one generator; every step's observations, rewards and counters."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        res = core.step(rng.uniform(-1.0, 1.0, (core.B, core.N, 2)))
        out.append((res.obs.copy(), res.reward.copy(), core.formed_run.copy(),
                    core.min_pair.copy(), core.gap_error.copy()))  # fmt: skip
    return out


# ------------------------------------------------------------------ the framed IP
@pytest.mark.parametrize("name", ["star", "heart"])
def test_framed_ip_gradient_matches_finite_differences(name):
    fs = FramedShape(get_shape(name), **POSE)
    x = np.random.default_rng(0).uniform(-2.0, 2.0, (64, 2))
    F, G = fs.ip_and_gradient(x)
    h = 1e-6
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        fd = (fs.ip(x + e) - fs.ip(x - e)) / (2 * h)
        np.testing.assert_allclose(G[:, k], fd, rtol=1e-5, atol=1e-6 * np.abs(G).max())
    # by definition F_t(c + s R q) = F(q)
    q = np.random.default_rng(1).uniform(-1.5, 1.5, (32, 2))
    np.testing.assert_allclose(fs.ip(fs.to_world(q)), get_shape(name).ip(q), rtol=1e-9,
                               atol=1e-12)  # fmt: skip


def test_framed_shape_agrees_with_a_refit_of_the_moved_shape():
    """The framed shape against a shape fitted anew (EFD and IP) to the moved contour. The
    fit is compared with the same fit of the contour at rest, seen through the frame, so
    that its own approximation error (the fit is equivariant) does not enter."""
    base = get_shape("star")
    refit = Shape.from_points(FramedShape(base, **POSE).sample(2048), base.n_harmonics)
    fs = FramedShape(Shape.from_points(base.sample(2048), base.n_harmonics), **POSE)
    size = float(fs.size)
    assert float(fs.perimeter) == pytest.approx(float(refit.perimeter), rel=1e-6)
    x = np.random.default_rng(2).uniform(-2.5, 2.5, (200, 2))
    th_f, d_f = fs.closest(x)
    th_r, d_r = refit.closest(x)
    np.testing.assert_allclose(d_f, d_r, atol=1e-6 * size)
    np.testing.assert_allclose(fs.efd(th_f), refit.efd(th_r), atol=1e-6 * size)
    far = d_f > 0.05
    assert np.array_equal(np.sign(fs.ip(x[far])), np.sign(refit.ip(x[far])))  # in / out
    on = fs.sample(64)
    g_f, g_r = fs.ip_gradient(on), refit.ip_gradient(on)
    cos = np.sum(g_f * g_r, axis=1) / np.linalg.norm(g_f, axis=1) / np.linalg.norm(g_r, axis=1)
    assert cos.min() > 0.9999  # the same normals on the curve
    # the two IPs are the same polynomial up to a factor (the fit normalises its scale)
    ratio = refit.ip(x) / fs.ip(x)
    np.testing.assert_allclose(ratio, np.median(ratio), rtol=1e-4)


def test_frame_velocity_is_the_motion_of_the_material_curve():
    motion = registry.MOVING_SCHEDULE.motion
    breathing = registry.BREATHING_SCHEDULE.motion
    base = get_shape("star")
    theta = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    h = 1e-4
    for m in (motion, breathing):
        for t in (3.0, 17.3, 40.0):
            fs = FramedShape.at(base, m.pose(t))
            ahead = FramedShape.at(base, m.pose(t + h)).efd(theta)
            behind = FramedShape.at(base, m.pose(t - h)).efd(theta)
            np.testing.assert_allclose(
                fs.frame_velocity(fs.efd(theta)), (ahead - behind) / (2 * h), atol=2e-5
            )
    speed = np.linalg.norm(motion.pose(np.linspace(0, 60, 7)).velocity, axis=1)
    np.testing.assert_allclose(speed, 0.3, rtol=1e-5)


# ------------------------------------------------------------------ the schedule
def test_switch_times_and_schedule_validation():
    s = registry.SWITCH_SCHEDULE
    assert s.index_at(np.arange(1200) * 0.05)[[399, 400, 799, 800]].tolist() == [0, 1, 1, 2]
    assert s.shapes == ("ellipse", "star", "heart") and not s.is_static and not s.moves
    assert FormationSchedule(("star",)).is_static
    with pytest.raises(ValueError, match="switch times"):
        FormationSchedule(("star", "ellipse"))
    with pytest.raises(ValueError, match="increase"):
        FormationSchedule(("star", "ellipse", "heart"), (5.0, 5.0))
    with pytest.raises(ValueError, match="at least 3 waypoints"):
        FrameMotion(waypoints=((0, 0), (1, 0)))
    with pytest.raises(ValueError, match="low <= high"):
        FrameMotion(scale_range=(1.3, 0.7))
    with pytest.raises(ValueError, match="needs a spacing"):
        TaskConfig(schedule=s)
    with pytest.raises(ValueError, match="not both"):
        TaskConfig(spacing="even", schedule=s, shape_sampler=registry.random_shape_sampler)
    far = FormationSchedule(("star",), motion=FrameMotion(waypoints=((3, 0), (0, 3), (-3, 0)),
                                                          speed=0.3))  # fmt: skip
    with pytest.raises(ValueError, match="outside the arena"):
        FormationCore(_config("moving_v1", schedule=far))
    tiny = FormationSchedule(("star",), motion=FrameMotion(scale_range=(0.01, 1.0)))
    with pytest.raises(ValueError, match="shrinks"):
        FormationCore(_config("moving_v1", schedule=tiny))


def test_a_switch_replaces_the_target_and_unlatches():
    quick = FormationSchedule.from_pairs("ellipse", ((0.5, "star"), (1.0, "heart")))
    core = FormationCore(_config("switch_v1", schedule=quick), 2)
    core.reset([np.random.default_rng(s) for s in (0, 1)])
    seen = []
    for _ in range(25):
        core.step(np.zeros((2, 6, 2)))
        seen.append((int(core.t[0]), core.shape_index.tolist(), core.shapes[0].name))
    assert seen[8] == (9, [0, 0], "ellipse") and seen[9] == (10, [1, 1], "star")
    assert seen[19] == (20, [2, 2], "heart")
    np.testing.assert_allclose(core.desired_gap, get_shape("heart").perimeter / 6)
    np.testing.assert_allclose(core.target_curve(0, 64), get_shape("heart").sample(64))


def test_the_schedule_is_deterministic_and_per_swarm():
    """Two runs are equal bit for bit; a swarm reset later runs its own schedule time,
    as a fresh single swarm does (swarms are independent)."""
    quick = FormationSchedule.from_pairs(
        "ellipse", ((0.5, "star"), (1.0, "heart")), registry.MOVING_SCHEDULE.motion
    )
    cfg = _config("moving_v1", schedule=quick)
    runs = []
    for _ in range(2):
        core = FormationCore(cfg, 2)
        core.reset([np.random.default_rng(s) for s in (3, 4)])
        runs.append(_run(core, 15))
    for a, b in zip(*runs):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    core = FormationCore(cfg, 2)  # the fused path, desynchronised
    core.reset([np.random.default_rng(s) for s in (3, 4)])
    _run(core, 15)
    core.reset([np.random.default_rng(s) for s in (3, 5)], index=[1])
    single = FormationCore(cfg, 1)
    single.reset([np.random.default_rng(5)])
    for _ in range(12):  # swarm 0 switches to the heart while swarm 1 is on the ellipse
        act = np.random.default_rng(9).uniform(-1.0, 1.0, (2, 6, 2))
        core.step(act)
        single.step(act[1:])
    assert core.shape_index.tolist() == [2, 1] and single.shape_index.tolist() == [1]
    np.testing.assert_array_equal(core.obs[1], single.obs[0])  # bit for bit
    np.testing.assert_array_equal(core.reward[1], single.reward[0])


# ------------------------------------------------------------------ static schedules
def test_a_static_schedule_is_the_static_task_bit_for_bit():
    static = FormationCore(_config("star6_v1"), 3)
    scheduled = FormationCore(_config("star6_v1", schedule=FormationSchedule(("star",))), 3)
    for core in (static, scheduled):
        core.reset([np.random.default_rng(s) for s in range(3)])
    np.testing.assert_array_equal(static.obs, scheduled.obs)
    for a, b in zip(_run(static, 40), _run(scheduled, 40)):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("fast", [False, True])
def test_a_frame_at_rest_gives_the_static_numbers_bit_for_bit(fast):
    """A frame at rest through the framed paths (the geometry mapped into the shape frame
    and back; the numpy reference path or the fused kernel) gives the static task's
    numbers on the same path exactly."""
    at_rest = FormationSchedule(("star",), motion=FrameMotion())
    static = make_core(_config("star6_v1"), 3, fast)
    framed = make_core(_config("star6_v1", schedule=at_rest), 3, fast)
    assert framed._dynamic and obs_dim(framed.config) == obs_dim(static.config) + 2
    for core in (static, framed):
        core.reset([np.random.default_rng(s) for s in range(3)])
    d = obs_dim(static.config)
    for a, b in zip(_run(static, 40), _run(framed, 40)):
        np.testing.assert_array_equal(a[0], b[0][..., :d])
        assert not b[0][..., d:].any()  # the frame does not move
        for x, y in zip(a[1:], b[1:]):
            np.testing.assert_array_equal(x, y)


def test_fused_and_reference_framed_paths_agree():
    """The fused kernel on a moving, scaling and switching target against the framed numpy
    reference path (the closest-point searches differ in rounding only)."""
    motion = FrameMotion(waypoints=registry.MOVING_PATH, speed=0.3, rotation_rate=0.1,
                         scale_range=(0.7, 1.3), scale_period=3.0)  # fmt: skip
    quick = FormationSchedule.from_pairs("ellipse", ((0.5, "star"), (1.0, "heart")), motion)
    cfg = _config("moving_v1", schedule=quick)
    cores = [make_core(cfg, 4, f) for f in (False, True)]
    for core in cores:
        core.reset([np.random.default_rng(s) for s in range(4)])
    for a, b in zip(_run(cores[0], 30), _run(cores[1], 30)):
        for x, y in zip(a, b):
            np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-6)
    for name in ("curve_dist", "curve_point", "tangent", "target", "G", "F", "frame_velocity"):
        np.testing.assert_allclose(getattr(cores[0], name), getattr(cores[1], name),
                                   rtol=1e-9, atol=1e-9, err_msg=name)  # fmt: skip
    assert cores[1].shape_index.tolist() == [2] * 4


# ------------------------------------------------------------------ observations, policy
def test_moving_observation_carries_the_frame_velocity():
    core = FormationCore(_config("moving_v1"), 2)
    core.reset([np.random.default_rng(s) for s in (0, 1)])
    _run(core, 5)
    p = core.frame_pose
    fs = FramedShape(
        core.shapes[0], p.center[:, None, :], p.angle[:, None], p.scale[:, None],
        p.velocity[:, None, :], p.angular_rate[:, None], p.scale_rate[:, None],
    )  # fmt: skip
    want = fs.frame_velocity(core.curve_point)
    np.testing.assert_allclose(core.frame_velocity, want, atol=1e-12)
    th = core.pose[..., 2]
    local = core.obs[..., OBS_INDEX["frame_velocity"]]
    back = np.stack([np.cos(th) * local[..., 0] - np.sin(th) * local[..., 1],
                     np.sin(th) * local[..., 0] + np.cos(th) * local[..., 1]], -1)  # fmt: skip
    np.testing.assert_allclose(back, want, atol=1e-6)


def test_controller_refuses_a_frame_velocity_of_the_wrong_shape():
    params = ControllerParams()
    poses = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    st = init_controller_state(poses, params)
    with pytest.raises(ValueError, match="frame_velocity must have shape"):
        controller_step(get_shape("star"), params, st, poses,
                        np.zeros((1, 2, 2, 2)), np.zeros((1, 2, 2), bool), 0.05, "unicycle",
                        frame_velocity=np.zeros((2, 2)))  # fmt: skip


@pytest.mark.parametrize("task", ["switch_v1", "moving_v1", "breathing_v1"])
def test_the_reference_policy_solves_each_dynamic_task(task):
    r = dynamic_metrics(task, run_dynamic(task, [0, 1, 2]))
    assert r.closest_pair >= 0.03
    if task == "switch_v1":
        assert r.switches == 6 and r.reformed_within_limit == 1.0 and r.order_kept == 1.0
    else:
        assert r.time_in_formation >= 0.9


# ------------------------------------------------------------------ the ids
@pytest.mark.parametrize("env_id", DYNAMIC_IDS)
def test_pettingzoo_checkers_on_the_dynamic_ids(env_id):
    """The AEC API, both seed tests and the render test (the parallel API test, the
    Gymnasium and Stable-Baselines3 checkers run on every v1 id elsewhere)."""
    pytest.importorskip("pygame")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # PettingZoo's checker resets with options={"options": 1}: a warning by design
        warnings.filterwarnings("ignore", message="unknown reset option")
        api_test(pettingzoo.make("aec", env_id), num_cycles=20)
        parallel_seed_test(lambda: pettingzoo.make("parallel", env_id), num_cycles=20)
        seed_test(lambda: pettingzoo.make("aec", env_id), num_cycles=20)
    render_test(lambda render_mode=None: pettingzoo.make("aec", env_id, render_mode=render_mode))


def test_a_moving_vector_env_pickles_and_goes_on_identically():
    v = gym.make_vec("formation_env/Moving-v1", num_envs=2, vectorization_mode="vector_entry_point")
    v.reset(seed=0)
    act = np.random.default_rng(0).uniform(-1, 1, v.action_space.shape).astype(np.float32)
    for _ in range(5):
        v.step(act)
    w = pickle.loads(pickle.dumps(v))
    for _ in range(3):
        np.testing.assert_array_equal(v.step(act)[0], w.step(act)[0])


def test_dynamic_harness_refuses_a_policy_spec_it_cannot_run() -> None:
    """``--policy`` takes a checkpoint spec; the analytic laws are chosen with ``--mode``."""
    from formation_env.baselines.dynamic import run_dynamic

    with pytest.raises(ValueError, match="ppo:PATH"):
        run_dynamic("Moving-v1", [0], max_cycles=2, checkpoint="robust")
    with pytest.raises(FileNotFoundError, match="no PPO checkpoint"):
        run_dynamic("Moving-v1", [0], max_cycles=2, checkpoint="ppo:runs/none/missing.zip")


def test_dynamic_harness_cli_refuses_a_missing_checkpoint_in_one_line(capsys) -> None:
    from formation_env.baselines.dynamic import main

    code = main(["--tasks", "Moving-v1", "--episodes", "1", "--policy", "ppo:runs/no/such.zip"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "no PPO checkpoint" in err
