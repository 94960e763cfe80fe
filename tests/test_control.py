"""Tests of formation_env.control, equation by equation, on an analytic circle.

The stand-in circle has the normalised IP ``F = (|x|² − r²) / (2r)`` (|∇F| = 1 on the
curve), the arc-length EFD ``x*(θ) = r (cos θ, sin θ)`` and an exact closest point, so the
controller can be checked against closed forms independently of the shapes package.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_env.control import (
    ControllerParams,
    ControllerState,
    controller_step,
    desired_spacing,
    init_controller_state,
    point_law,
)
from formation_env.control.coordination import (
    chain_springs,
    spring_constant,
    spring_stretch,
    spring_velocity,
)
from formation_env.control.formation import ip_velocity, tangent_rate
from formation_env.control.tracking import (
    filter_update,
    reference_inputs,
    samson_control,
    sinc,
    tracked_heading,
    tracking_errors,
)
from formation_env.dynamics import point_step, unicycle_step, wrap_angle
from formation_env.neighbors import two_nearest


class Circle:
    """Analytic circle with the Shape API used by the controller."""

    def __init__(self, r: float = 1.0) -> None:
        self.r = r
        self.name = "circle"
        self.size = r * np.sqrt(2.0)
        self.perimeter = 2.0 * np.pi * r
        self.center = np.zeros(2)

    def ip_and_gradient(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.asarray(xy, dtype=float)
        return (np.sum(xy * xy, axis=-1) - self.r**2) / (2 * self.r), xy / self.r

    def efd(self, theta: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, dtype=float)
        return self.r * np.stack([np.cos(theta), np.sin(theta)], axis=-1)

    def efd_derivative(self, theta: np.ndarray, order: int = 1) -> np.ndarray:
        theta = np.asarray(theta, dtype=float)
        if order == 1:
            return self.r * np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
        return -self.efd(theta)

    def closest(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.asarray(xy, dtype=float)
        theta = np.mod(np.arctan2(xy[..., 1], xy[..., 0]), 2 * np.pi)
        return theta, np.abs(np.linalg.norm(xy, axis=-1) - self.r)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.asarray(xy), axis=-1) < self.r


CIRCLE = Circle()


def _run(
    shape: Circle, params: ControllerParams, init: np.ndarray, steps: int, dt: float = 0.05
) -> tuple[np.ndarray, np.ndarray, object]:
    """Closed loop for tests; returns (poses history, commands history, final state)."""
    x = np.asarray(init, dtype=float)
    dynamics = "unicycle" if x.shape[-1] == 3 else "point"
    state = init_controller_state(x, params, shape)
    hist, cmds = [x.copy()], []
    for _ in range(steps):
        nb = two_nearest(x[..., :2])
        state, u = controller_step(shape, params, state, x, nb.rel, nb.mask, dt, dynamics)
        if dynamics == "point":
            x = point_step(x, u, dt, params.v_max)
        else:
            x = unicycle_step(x, u, dt, params.v_max, params.w_max)
        hist.append(x.copy())
        cmds.append(u)
    return np.array(hist), np.array(cmds), state


# ----------------------------------------------------------------------------- params


def test_params_defaults_and_validation() -> None:
    p = ControllerParams()
    assert (p.lam, p.d_des, p.k_far, p.k_near) == (3.0, 0.1, 2.0, 1.0)
    assert 0.8 <= p.eta <= 0.95
    assert p.phase1_law == "paper"
    with pytest.raises(ValueError, match="lam"):
        ControllerParams(lam=0.0)
    with pytest.raises(ValueError, match="eta"):
        ControllerParams(eta=1.0)
    with pytest.raises(ValueError, match="finite"):
        ControllerParams(d_des=float("nan"))
    with pytest.raises(ValueError, match="phase1_law"):
        ControllerParams(phase1_law="magic")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="ref_v_max"):
        ControllerParams(ref_v_max=2.0)
    printed = ControllerParams.printed()
    assert printed.spring_model == "linear" and printed.phase2_coupling == "additive"
    with pytest.raises(AttributeError):
        p.lam = 1.0  # type: ignore[misc]


def test_even_spacing() -> None:
    assert desired_spacing(ControllerParams(), 6.0, 5) == pytest.approx(0.1)
    even = ControllerParams(spacing="even")
    assert desired_spacing(even, 6.0, 5) == pytest.approx(1.2)
    with pytest.raises(ValueError, match="perimeter"):
        desired_spacing(even, None, 5)
    with pytest.raises(ValueError, match="n_robots"):
        desired_spacing(even, 6.0, 0)
    state = init_controller_state(np.zeros((1, 4, 2)) + [[[2, 0]]], even, CIRCLE)
    assert state.d_des == pytest.approx(2 * np.pi / 4)


# ----------------------------------------------------------------------------- eq. (18)


def test_spring_equilibrium_and_direction() -> None:
    rel = np.zeros((1, 3, 2, 2))
    rel[0, :, 0] = [[0.1, 0.0], [0.15, 0.0], [0.05, 0.0]]  # one neighbour at +x
    mask = np.zeros((1, 3, 2), dtype=bool)
    mask[0, :, 0] = True
    u, dist, active = spring_velocity(rel, mask, 0.1, 2.0, cutoff=0.3)
    assert np.allclose(u[0, 0], 0.0)  # at rest length: no force
    assert u[0, 1, 0] == pytest.approx(2.0 * 0.05)  # stretched: pulled towards it
    assert u[0, 2, 0] == pytest.approx(-2.0 * 0.05)  # compressed: pushed away
    assert np.allclose(dist[0, :, 0], [0.1, 0.15, 0.05]) and active[0, :, 0].all()
    # cut-off and masking switch springs off
    u2, _, act2 = spring_velocity(rel, mask, 0.1, 2.0, cutoff=0.12)
    assert u2[0, 1, 0] == 0.0 and not act2[0, 1, 0]


def test_spring_coincident_and_models() -> None:
    rel = np.zeros((1, 1, 2, 2))
    mask = np.ones((1, 1, 2), dtype=bool)
    for model in ("linear", "barrier"):
        u, _, _ = spring_velocity(rel, mask, 0.1, 1.0, 0.3, model=model)
        assert np.all(np.isfinite(u))
    d = np.array([0.02, 0.05, 0.0999, 0.1, 0.2])
    lin = spring_stretch(d, 0.1, "linear")
    bar = spring_stretch(d, 0.1, "barrier")
    assert np.allclose(bar[3:], lin[3:])  # stretch identical
    assert np.all(bar[:2] < lin[:2])  # compression stiffer
    assert bar[2] == pytest.approx(lin[2], rel=2e-3)  # same to first order at d_des


def test_spring_constant_switch() -> None:
    k = spring_constant(np.array([[0.5, 0.1, 0.5]]), np.array([[False, False, True]]), 2, 1, 0.25)
    assert k.tolist() == [[2.0, 1.0, 1.0]]


def test_chain_springs_end_robot() -> None:
    """An end robot's second neighbour (same side) is dropped; an interior one keeps both."""
    t_hat = np.array([[1.0, 0.0], [1.0, 0.0]])
    rel = np.array([[[0.1, 0.0], [0.2, 0.0]], [[0.1, 0.0], [-0.1, 0.0]]])
    active = np.ones((2, 2), dtype=bool)
    acting, s = chain_springs(rel, active, t_hat)
    assert acting.tolist() == [[True, False], [True, True]]
    assert np.allclose(s, [[0.1, 0.2], [0.1, -0.1]])


def test_spring_equilibrium_of_a_chain_on_the_circle() -> None:
    """Five point robots settle on the circle at d_des from their chain neighbours."""
    p = ControllerParams()
    ang = np.linspace(0, 0.3, 5)
    init = 1.3 * np.stack([np.cos(ang), np.sin(ang)], -1)[None]
    hist, _, _ = _run(CIRCLE, p, init, 500)
    final = hist[-1, 0]
    order = np.argsort(np.mod(np.arctan2(final[:, 1], final[:, 0]), 2 * np.pi))
    gaps = np.linalg.norm(np.diff(final[order], axis=0), axis=1)
    assert np.allclose(gaps, 0.1, atol=2e-3)
    assert np.allclose(np.linalg.norm(final, axis=1), 1.0, atol=1e-3)


# ----------------------------------------------------------------------------- eq. (25)


def test_ip_velocity_decays_F_exponentially() -> None:
    xy = np.array([[1.5, 0.3], [0.2, -0.1]])
    F, G = CIRCLE.ip_and_gradient(xy)
    u = ip_velocity(F, G, 3.0, 1e-2)
    g2 = np.sum(G * G, -1)
    assert np.allclose(np.sum(G * u, -1), -3.0 * F * g2 / (g2 + 1e-4))  # Ḟ = −λF (regularised)
    # at a critical point (∇F = 0) the regularised law is 0, not a division by zero
    u0 = ip_velocity(np.array([-0.5]), np.zeros((1, 2)), 3.0, 1e-2)
    assert np.all(u0 == 0.0)


def test_tangent_rate() -> None:
    t = np.array([[0.0, 2.0]])
    assert tangent_rate(t, np.array([[5.0, 1.0]]))[0] == pytest.approx(0.5)


# ----------------------------------------------------------------------------- phases


@pytest.mark.parametrize("start", [[2.5, -2.0], [0.3, 0.1]])
def test_phase1_reaches_circle_then_switches(start: list[float]) -> None:
    p = ControllerParams()
    hist, cmds, state = _run(CIRCLE, p, np.array([[start]]), 200)
    r = np.linalg.norm(hist[:, 0, 0], axis=-1)
    assert abs(r[-1] - 1.0) < 1e-3
    assert state.in_phase2[0, 0]
    assert np.all(np.linalg.norm(cmds, axis=-1) <= p.v_max + 1e-12)


def test_phase_switch_records_closest_parameter() -> None:
    p = ControllerParams()
    x = np.array([[[1.01, 0.0]]])  # on the curve within switch_distance, at θ = 0
    state = init_controller_state(x, p, CIRCLE)
    nb = two_nearest(x)
    state, _ = controller_step(CIRCLE, p, state, x, nb.rel, nb.mask, 0.05)
    assert state.in_phase2[0, 0]
    ahead = p.omega * 0.05  # φ advances by ω·dt (arc-length parametrisation)
    assert state.phase[0, 0] == pytest.approx(ahead)
    far = np.array([[[1.2, 0.0]]])
    s2 = init_controller_state(far, p, CIRCLE)
    s2, _ = controller_step(CIRCLE, p, s2, far, nb.rel, nb.mask, 0.05)
    assert not s2.in_phase2[0, 0]


def test_phase2_moves_counter_clockwise_at_omega() -> None:
    p = ControllerParams()
    hist, cmds, state = _run(CIRCLE, p, np.array([[[1.0, 0.0]]]), 200)
    speed = np.linalg.norm(cmds[50:, 0, 0], axis=-1)
    assert np.allclose(speed, p.omega * 1.0, rtol=1e-3)  # ω·L/(2π) on the unit circle
    theta = np.unwrap(np.arctan2(hist[:, 0, 0, 1], hist[:, 0, 0, 0]))
    assert theta[-1] - theta[0] == pytest.approx(p.omega * 200 * 0.05, rel=1e-2)


def test_additive_phase2_offsets_robots() -> None:
    """Printed law: springs fight the targets and push robots off the curve."""
    base = np.array([[[1.0, 0.0], [np.cos(0.05), np.sin(0.05)]]])  # 0.05 apart < d_des
    for coupling, bound in (("additive", 1e-3), ("parameter", 1e-3)):
        p = ControllerParams(phase2_coupling=coupling)
        hist, _, _ = _run(CIRCLE, p, base, 200)
        off = np.abs(np.linalg.norm(hist[-1, 0], axis=-1) - 1.0).max()
        gap = np.linalg.norm(hist[-1, 0, 0] - hist[-1, 0, 1])
        if coupling == "parameter":
            assert off < bound and gap == pytest.approx(0.1, abs=2e-3)
        else:
            assert off > bound  # measurable offset of the additive law


# ----------------------------------------------------------------------------- tracking


def test_sinc_and_filter() -> None:
    assert sinc(np.array(0.0)) == 1.0
    assert sinc(np.array(1e-9)) == pytest.approx(1.0)
    assert sinc(np.array(np.pi / 2)) == pytest.approx(2 / np.pi)
    # a ramp: after the transient the backward difference of the filtered signal is exact
    fp, fv = np.zeros(2), np.zeros(2)
    for k in range(200):
        fp, fv, acc = filter_update(fp, fv, np.array([0.3 * k * 0.05, 0.0]), 0.9, 0.05)
    assert np.allclose(fv, [0.3, 0.0], atol=1e-6) and np.allclose(acc, 0.0, atol=1e-5)


def test_reference_inputs_hold_heading_at_rest() -> None:
    u1r, u2r, th = reference_inputs(np.zeros((1, 2)), np.zeros((1, 2)), np.array([0.7]), 1e-3, 6)
    assert th[0] == 0.7 and u1r[0] == 0.0 and u2r[0] == 0.0
    u1r, u2r, th = reference_inputs(
        np.array([[0.0, 0.5]]), np.array([[-0.25, 0.0]]), np.array([0.0]), 1e-3, 6
    )
    assert th[0] == pytest.approx(np.pi / 2) and u1r[0] == pytest.approx(0.5)
    assert u2r[0] == pytest.approx(0.5)  # (ẋÿ − ẏẍ)/(ẋ² + ẏ²) = (0 + 0.125)/0.25


def test_samson_lyapunov_decay_for_moving_reference() -> None:
    """V = (e1² + e2²)/2 + e3²/(2 k_lat) decays while the reference keeps moving."""
    k1, k2, kl, dt = 3.0, 4.0, 16.0, 0.01
    W, R = 0.4, 1.0
    pose = np.array([1.3, -0.2, 2.0])
    vs = []
    for k in range(1500):
        t = k * dt
        pr = R * np.array([np.cos(W * t), np.sin(W * t)])
        th_r = W * t + np.pi / 2
        e = tracking_errors(pose, pr, np.array(th_r))
        vs.append(0.5 * (e[0] ** 2 + e[1] ** 2) + e[2] ** 2 / (2 * kl))
        u = samson_control(e, np.array(R * W), np.array(W), k1=k1, k2=k2, k_lat=kl)
        pose = unicycle_step(pose, u, dt, None, None)
    vs = np.array(vs)
    assert vs[-1] < 1e-6 * vs[0]
    assert np.all(np.diff(vs) <= 1e-9 * vs[0])  # monotone (sampled-data, small dt)
    assert tracked_heading(np.array(0.0), np.array(2.0), 0.1) == pytest.approx(0.1)
    assert float(wrap_angle(e[2])) == pytest.approx(0.0, abs=1e-3)


def test_unicycle_controller_tracks_circle_within_limits() -> None:
    p = ControllerParams()
    init = np.array([[[1.6, -0.4, 2.5]]])
    hist, cmds, state = _run(CIRCLE, p, init, 600)
    r = np.linalg.norm(hist[300:, 0, 0, :2], axis=-1)
    assert np.abs(r - 1.0).max() < 0.01
    assert np.all(np.abs(cmds[..., 0]) <= p.v_max + 1e-12)
    assert np.all(np.abs(cmds[..., 1]) <= p.w_max + 1e-12)
    assert state.in_phase2.all()


# ----------------------------------------------------------------------------- batch / edge


@pytest.mark.parametrize("n", [1, 2, 3, 7])
def test_any_n_and_batch_consistency(n: int) -> None:
    rng = np.random.default_rng(n)
    one = rng.uniform(-2, 2, (1, n, 2))
    batch = np.repeat(one, 3, axis=0)
    p = ControllerParams()
    h1, c1, _ = _run(CIRCLE, p, one, 60)
    h3, c3, _ = _run(CIRCLE, p, batch, 60)
    assert np.all(np.isfinite(h3))
    for b in range(3):
        assert np.allclose(h3[:, b], h1[:, 0], atol=1e-12)


def test_coinciding_robots_no_nan() -> None:
    p = ControllerParams()
    x = np.full((1, 4, 2), 1.5)
    hist, cmds, _ = _run(CIRCLE, p, x, 40)
    assert np.all(np.isfinite(hist)) and np.all(np.isfinite(cmds))
    xu = np.zeros((1, 3, 3)) + [1.5, 0.0, 0.0]
    hist, cmds, _ = _run(CIRCLE, p, xu, 40)
    assert np.all(np.isfinite(hist)) and np.all(np.isfinite(cmds))


def test_controller_step_bad_input() -> None:
    p = ControllerParams()
    x = np.zeros((1, 3, 2)) + 2.0
    state = init_controller_state(x, p, CIRCLE)
    nb = two_nearest(x)
    with pytest.raises(ValueError, match="dynamics"):
        controller_step(CIRCLE, p, state, x, nb.rel, nb.mask, 0.05, "tank")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="own"):
        controller_step(CIRCLE, p, state, x[:, :2], nb.rel, nb.mask, 0.05)
    with pytest.raises(ValueError, match="NaN"):
        controller_step(CIRCLE, p, state, x * np.nan, nb.rel, nb.mask, 0.05)
    with pytest.raises(ValueError, match="neighbor_rel"):
        controller_step(CIRCLE, p, state, x, nb.rel[:, :, :1], nb.mask, 0.05)
    with pytest.raises(ValueError, match="dt"):
        controller_step(CIRCLE, p, state, x, nb.rel, nb.mask, 0.0)
    with pytest.raises(ValueError, match="unicycle"):
        controller_step(CIRCLE, p, state, np.zeros((1, 3, 3)), nb.rel, nb.mask, 0.05, "unicycle")
    with pytest.raises(ValueError, match="pose_or_pos"):
        init_controller_state(np.zeros((3, 2)), p)


def test_robust_mode_runs_on_circle() -> None:
    p = ControllerParams(phase1_law="robust")
    hist, _, state = _run(CIRCLE, p, np.array([[[2.5, -2.0], [0.0, 0.05]]]), 200)
    assert np.abs(np.linalg.norm(hist[-1, 0], axis=-1) - 1.0).max() < 1e-3
    assert state.in_phase2.all()


def test_controller_step_rejects_a_fuzzy_neighbor_mask() -> None:
    """A float mask must be exactly 0/1: 0.5 or NaN would silently read as True."""
    p = ControllerParams()
    x = np.array([[[2.0, 0.0], [2.05, 0.0], [2.1, 0.0]]])
    nb = two_nearest(x)
    state = init_controller_state(x, p, CIRCLE)
    ok = nb.mask.astype(np.float32)
    controller_step(CIRCLE, p, state, x, nb.rel, ok, 0.05)  # exact 0/1 floats are fine
    for bad in (0.5, np.nan):
        fuzzy = ok.copy()
        fuzzy[0, 0, 0] = bad
        with pytest.raises(ValueError, match="neighbor_mask must be boolean"):
            controller_step(CIRCLE, p, state, x, nb.rel, fuzzy, 0.05)


# ----------------------------------------------------------------------------- signatures


def test_point_law_returns_state_then_velocity_like_controller_step() -> None:
    """``point_law`` answers ``(state, velocity)`` in the order of ``controller_step``, and
    the step for point robots is that velocity (no feed-forward, no separation cap)."""
    p = ControllerParams(point_separation=False)
    x = np.array([[[1.3, 0.2], [-0.4, 1.1], [0.1, -1.5]]])
    nb = two_nearest(x)
    state = init_controller_state(x, p, CIRCLE)
    st, u = point_law(
        CIRCLE, p, state, pos=x, neighbor_rel=nb.rel, neighbor_mask=nb.mask, dt=0.05,
        v_limit=p.v_max,
    )  # fmt: skip
    assert isinstance(st, ControllerState)
    assert u.shape == (1, 3, 2)
    st_step, u_step = controller_step(CIRCLE, p, state, x, nb.rel, nb.mask, 0.05)
    np.testing.assert_array_equal(u, u_step)
    np.testing.assert_array_equal(st.in_phase2, st_step.in_phase2)
    with pytest.raises(TypeError):
        point_law(CIRCLE, p, state, x, nb.rel, nb.mask, 0.05, p.v_max)  # type: ignore[misc]


def test_no_control_function_takes_a_long_positional_list() -> None:
    """Beyond eight positional parameters (those of ``controller_step``: shape, params,
    state, own, rel, mask, dt, dynamics) the rest are keyword-only, so two floats or two
    masks cannot be swapped silently."""
    import ast
    from pathlib import Path

    import formation_env.control as control

    long = []
    for path in sorted(Path(control.__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef):
                positional = node.args.posonlyargs + node.args.args
                if len(positional) > 8:
                    long.append(f"{path.name}:{node.name} ({len(positional)})")
    assert long == []
