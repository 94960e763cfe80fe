"""The portable controller equals the library's, command for command.

Why: ``formation_env/robotarium/portable.py`` is the law that runs on the Robotarium, a
numpy port of :func:`formation_env.control.controller_step`. A port that drifts from the
library would deploy a controller that was never evaluated; these tests hold it to the
library on random controller states (every branch: phase 1 and 2, robust latches, the
three couplings) and along an episode, with the library's own sensing and ring inputs.
"""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from formation_env.baselines.analytic import controller_params_for
from formation_env.baselines.robotarium import bundle_arrays, portable_params
from formation_env.control import (
    ControllerState,
    RingInputs,
    controller_step,
    init_controller_state,
)
from formation_env.neighbors import two_nearest
from formation_env.robotarium import initial_poses, robotarium_task_config
from formation_env.robotarium import portable as portable_module
from formation_env.robotarium.portable import PortableController, PortableShape
from formation_env.robotarium.profile import controller_overrides
from formation_env.task.spacing import desired_gap, ring

#: largest difference of a command between the port and the library
TOL = 1e-9


def _setup(task: str, n: int, mode: str = "robust", **overrides: object):
    config = robotarium_task_config(task, n)
    over = {**controller_overrides(config), **overrides}
    params = controller_params_for(config, mode, **over)
    pp = portable_params(config, mode)
    pp.update(dataclasses.asdict(params))  # the same overrides on both sides
    shape = PortableShape(bundle_arrays(config.shape))
    return config, params, PortableController(shape, pp)


def _library_inputs(config, x):
    """The reference policy's inputs from poses, float64: sensing and the ring fields."""
    shape = config.shape
    pos = x[:, :2]
    nb = two_nearest(pos[None], config.sensing_radius)
    if config.spacing is None:
        return nb.rel, nb.mask, None
    theta, _ = shape.closest(pos)
    r = ring(shape.arc_length(theta)[None], np.array([shape.perimeter]))
    want = desired_gap(config.spacing, config.d_des, shape.perimeter, config.n_robots)[0]
    clip = 3.0 * config.arena_half_size
    ring_in = RingInputs(
        np.clip(r.ahead - want, -clip, clip), np.clip(r.behind - want, -clip, clip), r.head
    )
    return nb.rel, nb.mask, ring_in


def _random_state(rng, config, params, x) -> ControllerState:
    """A controller state with every branch populated: robots in both phases, latched
    fallbacks, stale check distances, a moving filter."""
    n = config.n_robots
    st = init_controller_state(x[None], params, config.shape)
    theta = rng.uniform(0, 2 * np.pi, n)
    on_curve = config.shape.efd(theta)
    in_p2 = rng.random(n) < 0.5
    ref = np.where(in_p2[:, None], on_curve, x[:, :2] + rng.normal(0, 0.05, (n, 2)))
    check = np.where(rng.random(n) < 0.5, rng.uniform(0.0, 0.5, n), np.nan)
    return dataclasses.replace(
        st,
        step=int(rng.integers(0, 10)),
        ref_pos=ref[None],
        filt_pos=(ref + rng.normal(0, 0.01, (n, 2)))[None],
        filt_vel=rng.normal(0, 0.1, (1, n, 2)),
        theta_r=rng.uniform(-np.pi, np.pi, (1, n)),
        in_phase2=in_p2[None],
        phase=np.where(in_p2, theta, 0.0)[None],
        fallback=(~in_p2 & (rng.random(n) < 0.3))[None],
        check_dist=check[None],
        prev_dist=np.where(rng.random((1, n, 2)) < 0.5, rng.uniform(0.1, 0.4, (1, n, 2)), np.nan),
    )


def _to_portable(st: ControllerState) -> dict:
    keys = ("ref_pos", "filt_pos", "filt_vel", "theta_r", "in_phase2", "phase", "fallback")
    out = {k: np.array(getattr(st, k)[0]) for k in keys}
    out.update(
        step=st.step,
        d_des=st.d_des,
        check_dist=np.array(st.check_dist[0]),
        prev_dist=np.array(st.prev_dist[0]),
    )
    return out


def _random_poses(rng, config, n):
    """Poses near the curve and away from it, inside the arena."""
    x0 = initial_poses(config, int(rng.integers(1 << 30)))
    poses = x0.T.copy()
    near = rng.random(n) < 0.5
    pts = config.shape.efd(rng.uniform(0, 2 * np.pi, n)) + rng.normal(0, 0.01, (n, 2))
    poses[near, :2] = pts[near]
    return poses


CASES = [
    ("Star6-v2", 12, "robust", {}),
    ("Ellipse5-v2", 6, "robust", {}),
    ("star6chain_v2", 6, "robust", {}),
    ("Star6-v2", 6, "paper", {}),
    ("Star6-v0", 6, "robust", {}),  # no spacing: the "parameter" coupling
    ("Ellipse5-v0", 6, "robust", {"phase2_coupling": "additive", "damping": 0.5}),
    ("Star6-v2", 6, "robust", {"track_reference": "raw", "spring_model": "linear"}),
]


@pytest.mark.parametrize(("task", "n", "mode", "over"), CASES)
def test_random_states(task: str, n: int, mode: str, over: dict) -> None:
    config, params, pc = _setup(task, n, mode, **over)
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(15):
        x = _random_poses(rng, config, n)
        st = _random_state(rng, config, params, x)
        rel, mask, ring_in = _library_inputs(config, x)
        st2, cmd = controller_step(
            config.shape, params, st, x[None], rel, mask, config.dt, "unicycle", ring=ring_in
        )
        pc.state = _to_portable(st)
        got = pc.step(x)
        worst = max(worst, float(np.abs(got - cmd[0]).max()))
        nxt = pc.state
        assert np.array_equal(nxt["in_phase2"], st2.in_phase2[0])
        assert np.array_equal(nxt["fallback"], st2.fallback[0])
        np.testing.assert_allclose(nxt["ref_pos"], st2.ref_pos[0], rtol=0, atol=TOL)
        np.testing.assert_allclose(nxt["phase"], st2.phase[0], rtol=0, atol=TOL)
    assert worst <= TOL


@pytest.mark.parametrize(("task", "n"), [("Star6-v2", 12), ("Ellipse5-v2", 6)])
def test_along_an_episode(task: str, n: int) -> None:
    """Driven by the library's commands (unicycle Euler steps, as rps integrates), the
    port's commands stay within TOL of the library's at every step."""
    config, params, pc = _setup(task, n)
    x = initial_poses(config, 3).T.copy()
    st = init_controller_state(x[None], params, config.shape)
    dt, worst = config.dt, 0.0
    for _ in range(400):
        rel, mask, ring_in = _library_inputs(config, x)
        st, cmd = controller_step(
            config.shape, params, st, x[None], rel, mask, dt, "unicycle", ring=ring_in
        )
        got = pc.step(x)
        worst = max(worst, float(np.abs(got - cmd[0]).max()))
        v, w = cmd[0, :, 0], cmd[0, :, 1]
        x[:, 0] += dt * np.cos(x[:, 2]) * v
        x[:, 1] += dt * np.sin(x[:, 2]) * v
        x[:, 2] = np.arctan2(np.sin(x[:, 2] + dt * w), np.cos(x[:, 2] + dt * w))
    assert st.in_phase2.any()  # the episode reached phase 2
    assert worst <= TOL


def test_shape_functions_match_the_library() -> None:
    config = robotarium_task_config("Star6-v2", 6)
    lib = config.shape
    port = PortableShape(bundle_arrays(lib))
    rng = np.random.default_rng(1)
    xy = rng.uniform(-1.0, 1.0, (300, 2))
    f, g = lib.ip_and_gradient(xy)
    pf, pg = port.ip_and_gradient(xy)
    np.testing.assert_allclose(pf, f, rtol=0, atol=1e-11)
    np.testing.assert_allclose(pg, g, rtol=0, atol=1e-10)
    th, d = lib.closest(xy)
    pth, pd = port.closest(xy)
    np.testing.assert_allclose(pd, d, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pth, th, rtol=0, atol=1e-9)
    t = rng.uniform(-7, 14, 500)
    np.testing.assert_allclose(port.arc_length(t), lib.arc_length(t), rtol=0, atol=1e-12)
    for order in (0, 1, 2):
        ref = lib.efd(t) if order == 0 else lib.efd_derivative(t, order)
        np.testing.assert_allclose(port.efd(t, order), ref, rtol=0, atol=1e-12)


def test_the_port_imports_only_numpy_and_the_standard_library() -> None:
    """The Robotarium offers numpy, scipy and rps: the port must not need formation_env."""
    tree = ast.parse(Path(portable_module.__file__).read_text(encoding="utf-8"))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            roots.add((node.module or "").split(".")[0])
    assert roots <= {"__future__", "collections", "json", "math", "typing", "numpy"}, roots


def test_limit_wheels_keeps_the_wheels_within_the_limit() -> None:
    rng = np.random.default_rng(0)
    dxu = np.vstack([rng.uniform(-0.2, 0.2, 50), rng.uniform(-3.6, 3.6, 50)])
    out = portable_module.limit_wheels(dxu, 12.5, 0.016, 0.105)
    left = (2 * out[0] - 0.105 * out[1]) / (2 * 0.016)
    right = (2 * out[0] + 0.105 * out[1]) / (2 * 0.016)
    assert np.max(np.abs(np.stack([left, right]))) <= 12.5 * (1 + 1e-12)
    ratio = out / np.where(dxu == 0, 1, dxu)
    np.testing.assert_allclose(ratio[0], ratio[1])  # one factor: the curvature is kept


def test_the_reference_policy_in_the_env_agrees() -> None:
    """The reference policy itself (AnalyticPolicy on the env's float32 observations, with
    the profile's overrides) against the port on the env's float64 poses: equal up to the
    observations' float32 rounding, carried through the controller's state."""
    import formation_env
    from formation_env.baselines.analytic import AnalyticPolicy

    config = robotarium_task_config("Ellipse5-v2", 6)
    env = formation_env.parallel_env(config=config)
    obs, _ = env.reset(seed=0)
    policy = AnalyticPolicy(env, "robust", **controller_overrides(config))
    policy.reset(0)
    pc = PortableController(PortableShape(bundle_arrays(env.shape)), portable_params(config))
    scale = config.action_scale
    worst = 0.0
    for _ in range(250):
        pose = np.array(env.core.pose[0])
        act = policy.act(obs)
        cmd = np.stack([act[a] for a in env.agents]).astype(np.float64) * scale
        got = np.clip(pc.step(pose) / scale, -1.0, 1.0) * scale
        worst = max(worst, float(np.abs(got - cmd).max()))
        obs, *_ = env.step(act)
    assert pc.state["in_phase2"].any()
    assert worst < 1e-3
