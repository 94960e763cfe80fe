"""The complete analytic formation controller: a small state and one batched step.

Design
    The controller is a pure function ``controller_step(shape, params, state, own, rel,
    mask, dt, dynamics) -> (state', command)`` on a small immutable
    :class:`ControllerState`, vectorised over ``(B, N)`` (B swarms, N robots) with no
    Python loop over robots or swarms. It sees what a robot could sense: its own pose
    (or position) and its two nearest neighbours' *relative* positions with a validity mask
    (see :mod:`formation_env.neighbors`). The paper reproduction, the basin study, the
    environments' analytic reference policy and the benchmarks all call this one function,
    so it is the single source of truth for sections 3-4.

Point robots (eq. (16)-(31))
    The command is the velocity ``u_total = u_form + u_coord`` (eq. (17)), saturated to
    ``v_max``. ``u_form`` is phase 1 (IP, eq. (25), regularised; optionally the robust
    fallback) until the robot is within ``switch_distance`` of the curve (measured with
    ``shape.closest``, only for robots whose first-order distance ``|F|/‖∇F‖`` says they
    may be close), then phase 2 (EFD tracking, eq. (31)) for good. ``u_coord`` is eq. (18)
    with k = ``k_far`` / ``k_near`` and the cut-off ``sensing_factor · d_des``.

Phase-2 coupling
    ``"additive"`` is the paper: ``u = λ(x*(φ_i) − p) + ẋ* + u_coord`` with ``φ̇_i`` fixed.
    The springs then fight the fixed targets: a robot settles where ``λ·offset`` balances
    the spring force, off its target and off the curve. ``"parameter"`` (ours, the
    default) feeds the tangential component of the chain springs (the nearest neighbour
    ahead and the nearest behind, :func:`~formation_env.control.coordination.chain_springs`)
    into the robot's own parameter, ``φ̇_i = φ̇_0 + (x*' · u_t)/‖x*'‖²``, and keeps of the
    normal component only the push of compressed springs (collision avoidance), so robots
    slide along the curve to the spacing equilibrium and the target stays on the curve.
    ``φ̇_0`` is ω in normalised arc length (eq. (3)): ``ω·(L/2π)/‖x*'(φ_i)‖``.

Unicycles (section 4.4, eq. (8)-(15))
    Each robot carries a virtual point particle (``state.ref_pos``), initialised at its
    position and driven by the point law above (speed limit ``ref_v_max`` < ``v_max`` so
    the robot can catch up; the springs use the sensed relative positions of the real
    robots). The robot tracks it with :mod:`formation_env.control.tracking`: filter,
    backward differences, θ_r, Samson's law, then actuator saturation. At step k the
    filter takes in ``p_r[k]``; the robot's pose is compared with the filtered particle
    ``p_f[k]`` and the heading ``θ_r`` advanced by half a sample (the reasons and
    measurements are in :mod:`formation_env.control.tracking`); the particle then
    advances to ``p_r[k+1]``. Two safeguards of ours act only on unicycles: a reference
    governor (the particle and its phase-2 clock slow down while the robot lags it by more
    than ``governor_min``) and speed-and-separation monitoring (``u1`` drops to 0 towards
    a sensed neighbour closer than ``safety_distance``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_env.control.coordination import (
    compressed_normal_velocity,
    curve_spring_velocity,
    spring_constant,
    spring_velocity,
)
from formation_env.control.formation import (
    ip_velocity,
    phase2_velocity,
    ring_speed,
    robust_phase1,
    tangent_rate,
)
from formation_env.control.params import ControllerParams, desired_spacing
from formation_env.control.tracking import (
    filter_update,
    reference_inputs,
    samson_control,
    tracked_heading,
    tracking_errors,
)
from formation_env.dynamics import saturate_speed, saturate_unicycle

__all__ = [
    "ControllerState",
    "RingInputs",
    "Dynamics",
    "init_controller_state",
    "controller_step",
    "point_law",
]

Dynamics = Literal["point", "unicycle"]


class RingInputs(NamedTuple):
    """What each robot knows of its ring links along the curve (the env's ring
    observations, :mod:`formation_env.task.spacing`), for ``phase2_coupling="ring"``.

    Attributes:
        ahead_error: ``(B, N)`` arc gap to the robot ahead minus the desired gap.
        behind_error: ``(B, N)`` arc gap from the robot behind minus the desired gap.
        head: ``(B, N)`` bool, this robot's gap ahead is the swarm's largest.
    """

    ahead_error: NDArray[np.float64]
    behind_error: NDArray[np.float64]
    head: NDArray[np.bool_]


@dataclass(frozen=True)
class ControllerState:
    """Internal state of the controller for a batch of swarms.

    Attributes:
        time: seconds since the start.
        step: number of steps taken.
        d_des: the spring length in use (``d_des`` or ``perimeter / N``).
        dynamics: ``"point"`` or ``"unicycle"``.
        ref_pos: ``(B, N, 2)`` virtual reference particle (unicycles); for points the last
            position seen.
        filt_pos: ``(B, N, 2)`` low-pass filtered reference, eq. (10).
        filt_vel: ``(B, N, 2)`` its backward-difference velocity, eq. (11).
        theta_r: ``(B, N)`` reference heading, held while the reference is at rest.
        in_phase2: ``(B, N)`` bool, robot has reached the curve (per-robot switch).
        phase: ``(B, N)`` φ_i, the robot's curve parameter in phase 2 (θ_i + ωt + spring
            share); meaningless in phase 1.
        fallback: ``(B, N)`` bool, robust mode: latched to the closest-point law.
        check_dist: ``(B, N)`` robust mode: distance at the last cross-check (NaN = none).
        prev_dist: ``(B, N, 2)`` spring lengths of the last step (NaN = none), for damping.
    """

    time: float
    step: int
    d_des: float
    dynamics: str
    ref_pos: NDArray[np.float64]
    filt_pos: NDArray[np.float64]
    filt_vel: NDArray[np.float64]
    theta_r: NDArray[np.float64]
    in_phase2: NDArray[np.bool_]
    phase: NDArray[np.float64]
    fallback: NDArray[np.bool_]
    check_dist: NDArray[np.float64]
    prev_dist: NDArray[np.float64]

    @property
    def batch_shape(self) -> tuple[int, int]:
        """``(B, N)``."""
        return self.in_phase2.shape  # type: ignore[return-value]


def _finite(x: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def init_controller_state(
    pose_or_pos: ArrayLike, params: ControllerParams, shape: Any | None = None
) -> ControllerState:
    """Initial controller state for robots at ``pose_or_pos``.

    Args:
        pose_or_pos: unicycle poses ``(B, N, 3)`` or point positions ``(B, N, 2)``; the last
            dimension selects the dynamics.
        params: controller parameters.
        shape: the formation shape; required for ``spacing="even"`` (its perimeter).

    Returns:
        A fresh :class:`ControllerState` (all robots in phase 1, filter at rest).

    Raises:
        ValueError: on a wrong shape, NaN/inf, or a missing shape for even spacing.
    """
    x = _finite(pose_or_pos, "pose_or_pos")
    if x.ndim != 3 or x.shape[-1] not in (2, 3):
        raise ValueError(
            f"pose_or_pos must be (B, N, 2) positions or (B, N, 3) poses, got {x.shape}"
        )
    B, N = x.shape[:2]
    if B < 1 or N < 1:
        raise ValueError(f"need at least one swarm and one robot, got {x.shape}")
    dynamics = "unicycle" if x.shape[-1] == 3 else "point"
    perimeter = None if shape is None else float(shape.perimeter)
    d_des = desired_spacing(params, perimeter, N)
    pos = x[..., :2].copy()
    heading = x[..., 2].copy() if dynamics == "unicycle" else np.zeros((B, N))
    return ControllerState(
        time=0.0,
        step=0,
        d_des=d_des,
        dynamics=dynamics,
        ref_pos=pos,
        filt_pos=pos.copy(),
        filt_vel=np.zeros((B, N, 2)),
        theta_r=heading,
        in_phase2=np.zeros((B, N), dtype=bool),
        phase=np.zeros((B, N)),
        fallback=np.zeros((B, N), dtype=bool),
        check_dist=np.full((B, N), np.nan),
        prev_dist=np.full((B, N, 2), np.nan),
    )


def point_law(
    shape: Any,
    params: ControllerParams,
    state: ControllerState,
    *,
    pos: NDArray[np.float64],
    neighbor_rel: NDArray[np.float64],
    neighbor_mask: NDArray[np.bool_],
    dt: float,
    v_limit: float,
    time_scale: NDArray[np.float64] | None = None,
    ring: RingInputs | None = None,
) -> tuple[ControllerState, NDArray[np.float64]]:
    """The point-particle controller, eq. (16)-(31), at positions ``pos``.

    Everything after ``state`` is keyword-only: the law is evaluated at the robots (point)
    or at their virtual particles (unicycle) with different limits, and names keep the
    two calls apart.

    Args:
        shape: the formation shape.
        params: controller parameters.
        state: the present state (its phase flags, parameters, robust latches).
        pos: where the law is evaluated ``(B, N, 2)``: the robots (point) or the virtual
            particles (unicycle).
        neighbor_rel: ``(B, N, 2, 2)`` sensed neighbour minus own position.
        neighbor_mask: ``(B, N, 2)`` sensed neighbours.
        dt: control period.
        v_limit: speed limit of the resulting velocity.
        time_scale: ``(B, N)`` factor on the phase-2 clock (the unicycle's reference
            governor); None = 1.
        ring: the ring links, required by ``phase2_coupling="ring"``.

    Returns:
        ``(state, velocity (B, N, 2))``, in the order of :func:`controller_step`: the state
        with updated phase flags, parameters, robust latches and spring lengths (time,
        filter and reference untouched).
    """
    B, N = pos.shape[:2]
    lam = params.lam
    F, G = shape.ip_and_gradient(pos)  # F: (B, N), G: (B, N, 2)
    F = np.asarray(F, dtype=np.float64).reshape(B, N)
    G = np.asarray(G, dtype=np.float64).reshape(B, N, 2)
    gnorm = np.sqrt(np.sum(G * G, axis=-1))  # (B, N)

    # --- per-robot phase switch: has this robot reached the curve? -------------------
    in_p2 = state.in_phase2.copy()
    phase = state.phase.copy()
    est = np.abs(F) / np.sqrt(gnorm * gnorm + params.grad_eps**2)  # first-order distance
    cand = ~in_p2 & (est < 3.0 * params.switch_distance)
    if np.any(cand):
        theta_c, d_c = shape.closest(pos[cand])
        hit = np.asarray(d_c) <= params.switch_distance
        idx = np.nonzero(cand)
        hit_b, hit_n = idx[0][hit], idx[1][hit]
        in_p2[hit_b, hit_n] = True
        phase[hit_b, hit_n] = np.asarray(theta_c, dtype=np.float64)[hit]

    # --- coordination, eq. (18) -------------------------------------------------------
    k = spring_constant(np.abs(F), in_p2, params.k_far, params.k_near, params.k_switch_distance)
    u_coord, dist, active = spring_velocity(
        neighbor_rel,
        neighbor_mask,
        state.d_des,
        k,
        params.sensing_factor * state.d_des,
        damping=params.damping,
        prev_dist=state.prev_dist,
        dt=dt,
        model=params.spring_model,
    )

    # --- phase 1, eq. (25) (paper or robust) ------------------------------------------
    p1 = ~in_p2
    u_ip = saturate_speed(ip_velocity(F, G, lam, params.grad_eps), v_limit)
    fallback, check_dist = state.fallback, state.check_dist
    if params.phase1_law == "robust":
        every = int(params.robust_check_every)
        u_form1, fallback, check_dist = robust_phase1(
            shape,
            pos,
            u_ip,
            gnorm,
            p1,
            fallback=state.fallback,
            check_dist=state.check_dist,
            check_now=state.step % every == 0,
            lam=lam,
            v_max=v_limit,
            window=every * dt,
            grad_min=params.robust_grad_min,
            cos_min=params.robust_cos_min,
            progress=params.robust_progress,
            far_distance=2.0 * params.switch_distance,
        )
    else:
        u_form1 = u_ip
    u = u_form1 + u_coord  # phase-1 robots, eq. (17)

    # --- phase 2, eq. (26)-(31) -------------------------------------------------------
    if np.any(in_p2):
        ph = phase[in_p2]  # (M,)
        p2_pos = pos[in_p2]  # (M, 2)
        tangent = shape.efd_derivative(ph, 1)  # (M, 2)
        speed = np.sqrt(np.sum(tangent * tangent, axis=-1))  # ‖x*'(φ)‖, (M,)
        t_hat = tangent / np.maximum(speed, 1e-12)[:, None]
        # eq. (3): θ is normalised arc length, so θ = ωt travels at ω·L/(2π) along the
        # curve; dividing by ‖x*'‖ keeps that speed for EFDs that are not arc-length exact
        if params.phase2_clock == "arc_length":
            rate = params.omega * (float(shape.perimeter) / (2.0 * np.pi))
            rate = rate / np.maximum(speed, 1e-12)
        else:  # θ_i + ωt in the EFD's own parameter
            rate = np.full(ph.shape, params.omega)
        if params.phase2_coupling == "ring":
            if ring is None:
                raise ValueError("phase2_coupling='ring' needs the ring inputs (RingInputs)")
            base = params.omega * float(shape.perimeter) / (2.0 * np.pi)  # v0, units/s
            arc_rate = ring_speed(
                base,
                ring.ahead_error[in_p2],
                ring.behind_error[in_p2],
                ring.head[in_p2],
                spacing=params.ring_spacing,
                gain=params.ring_gain,
                max_extra=params.ring_max_extra,
            )  # (M,) units/s along the curve
            rate = arc_rate / np.maximum(speed, 1e-12)
            rel2 = neighbor_rel[in_p2]
            act2 = active[in_p2]
            dist2 = dist[in_p2]
            k2 = k[in_p2]
            # springs only push: the ring law does the spacing along the curve
            u_t, _ = curve_spring_velocity(
                rel2, act2, dist2, state.d_des, k2, t_hat,
                neighbor_on_curve=np.zeros(act2.shape, dtype=bool), model=params.spring_model,
            )  # fmt: skip
            rate = rate + tangent_rate(tangent, u_t)
            v2 = phase2_velocity(shape, ph, rate, p2_pos, lam=lam, dt=dt)
            v2 = v2 + compressed_normal_velocity(
                rel2, act2, dist2, state.d_des, k2, t_hat, model=params.spring_model
            )
        elif params.phase2_coupling == "parameter":
            rel2 = neighbor_rel[in_p2]  # (M, 2, 2)
            act2 = active[in_p2]  # (M, 2)
            dist2 = dist[in_p2]  # (M, 2)
            k2 = k[in_p2]  # (M,)
            # which sensed neighbours are on the curve themselves (first-order distance)
            Fn, Gn = shape.ip_and_gradient(p2_pos[:, None, :] + rel2)  # (M, 2), (M, 2, 2)
            est_n = np.abs(Fn) / np.sqrt(np.sum(Gn * Gn, axis=-1) + params.grad_eps**2)
            on_curve = est_n <= 2.0 * params.switch_distance
            u_t, _ = curve_spring_velocity(
                rel2, act2, dist2, state.d_des, k2, t_hat,
                neighbor_on_curve=on_curve, model=params.spring_model,
            )  # fmt: skip
            rate = rate + tangent_rate(tangent, u_t)
            v2 = phase2_velocity(shape, ph, rate, p2_pos, lam=lam, dt=dt)
            v2 = v2 + compressed_normal_velocity(
                rel2, act2, dist2, state.d_des, k2, t_hat, model=params.spring_model
            )
        else:  # the printed law: eq. (31) plus the full spring force, eq. (17)
            v2 = phase2_velocity(shape, ph, rate, p2_pos, lam=lam, dt=dt) + u_coord[in_p2]
        u[in_p2] = v2
        scale = 1.0 if time_scale is None else time_scale[in_p2]
        phase[in_p2] = ph + rate * dt * scale
    u = saturate_speed(u, v_limit)
    new_state = replace(
        state,
        in_phase2=in_p2,
        phase=phase,
        fallback=fallback,
        check_dist=check_dist,
        prev_dist=np.where(neighbor_mask, dist, np.nan),
    )
    return new_state, u


def _separation_monitor(
    cmd: NDArray[np.float64],
    heading: NDArray[np.float64],
    rel: NDArray[np.float64],
    mask: NDArray[np.bool_],
    params: ControllerParams,
) -> NDArray[np.float64]:
    """Speed-and-separation monitoring of a unicycle (ours): slow down towards a neighbour.

    The spring law keeps the *virtual particles* apart, but a unicycle that has to turn
    around drives along its own heading and can cut across a neighbour (docs/paper.md,
    unicycles that start in a tight group). Where a sensed
    neighbour lies ahead in the direction of motion (positive cosine) and closer than
    ``safety_distance``, ``u1`` is scaled by ``(d − safety_stop) / (safety_distance −
    safety_stop)``, clipped to [0, 1]; turning is never limited.

    Args:
        cmd: saturated ``(u1, u2)`` ``(B, N, 2)``.
        heading: robot headings ``(B, N)``.
        rel: neighbour minus own position ``(B, N, 2, 2)``.
        mask: sensed neighbours ``(B, N, 2)``.
        params: controller parameters.

    Returns:
        The monitored command ``(B, N, 2)``.
    """
    motion = np.sign(cmd[..., 0])[..., None] * np.stack([np.cos(heading), np.sin(heading)], -1)
    d = np.sqrt(np.sum(rel * rel, axis=-1))  # (B, N, 2)
    ahead = np.einsum("bnsk,bnk->bns", rel, motion) > 0.0
    span = params.safety_distance - params.safety_stop
    f = np.clip((d - params.safety_stop) / span, 0.0, 1.0)
    f = np.where(mask & ahead, f, 1.0).min(axis=-1)  # (B, N)
    out = cmd.copy()
    out[..., 0] *= f
    return out


def _point_separation(
    u: NDArray[np.float64],
    rel: NDArray[np.float64],
    mask: NDArray[np.bool_],
    stop: float,
    dt: float,
) -> NDArray[np.float64]:
    """Separation monitoring of a point robot (ours): a discrete-time barrier.

    The velocity's component towards each sensed neighbour is capped at
    ``(d − stop) / (2·dt)``: in one control period the robot closes at most half of the
    margin above ``stop``, so two robots that both approach never cross ``stop`` between
    two samples. Motion sideways or away is kept. (A continuous-time zone would not do:
    two points at full speed close 0.1 per step.)

    Args:
        u: velocities ``(B, N, 2)``.
        rel: neighbour minus own position ``(B, N, 2, 2)``.
        mask: sensed neighbours ``(B, N, 2)``.
        stop: the distance never to go below (``safety_stop``).
        dt: control period.

    Returns:
        The monitored velocities ``(B, N, 2)``.
    """
    d = np.sqrt(np.sum(rel * rel, axis=-1))  # (B, N, 2)
    r_hat = rel / np.maximum(d, 1e-12)[..., None]
    cap = np.maximum(d - stop, 0.0) / (2.0 * dt)  # (B, N, 2)
    out = u.copy()
    for slot in range(2):  # the two neighbour slots, in order
        toward = np.sum(out * r_hat[..., slot, :], axis=-1)  # (B, N)
        cut = np.where(mask[..., slot], np.maximum(toward - cap[..., slot], 0.0), 0.0)
        out -= cut[..., None] * r_hat[..., slot, :]
    return out


def controller_step(
    shape: Any,
    params: ControllerParams,
    state: ControllerState,
    own: ArrayLike,
    neighbor_rel: ArrayLike,
    neighbor_mask: ArrayLike,
    dt: float,
    dynamics: Dynamics = "point",
    *,
    ring: RingInputs | None = None,
    frame_velocity: ArrayLike | None = None,
) -> tuple[ControllerState, NDArray[np.float64]]:
    """One control step for every robot of every swarm.

    Args:
        shape: the formation shape (:class:`formation_env.shapes.Shape` API).
        params: controller parameters.
        state: the controller state from :func:`init_controller_state` or the last step.
        own: ``(B, N, 2)`` positions (point) or ``(B, N, 3)`` poses (unicycle).
        neighbor_rel: ``(B, N, 2, 2)`` neighbour minus own position (world frame).
        neighbor_mask: ``(B, N, 2)`` bool, neighbour sensed.
        dt: control period in seconds (also the sampling time T of eq. (11)).
        dynamics: ``"point"`` or ``"unicycle"``.
        ring: the ring links along the curve (``phase2_coupling="ring"`` only).
        frame_velocity: ``(B, N, 2)`` velocity of a moving target frame at each robot's
            curve point (world frame), added to the law's velocity (for unicycles to the
            virtual particle's, which the robot tracks with the motion fed forward by
            the filter's differences); ``None`` for a target at rest. ``shape`` is then
            the target at the present time (a
            :class:`~formation_env.task.schedule.FramedShape`).

    Returns:
        ``(new_state, command)`` with ``command (B, N, 2)``: the velocity (vx, vy) for
        points, saturated to ``v_max``; (u1, u2) for unicycles, clipped to
        ``|u1| ≤ v_max, |u2| ≤ w_max``.

    Raises:
        ValueError: on wrong shapes, NaN/inf, a bad ``dt`` or an unknown ``dynamics``.
    """
    if dynamics not in ("point", "unicycle"):
        raise ValueError(f"unknown dynamics {dynamics!r}; use 'point' or 'unicycle'")
    dt = float(dt)
    if not math.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be a finite positive number, got {dt!r}")
    B, N = state.batch_shape
    own_arr = _finite(own, "own")
    want = 3 if dynamics == "unicycle" else 2
    if own_arr.shape != (B, N, want):
        raise ValueError(
            f"own must have shape {(B, N, want)} for dynamics={dynamics!r}, got {own_arr.shape}"
        )
    rel = _finite(neighbor_rel, "neighbor_rel")
    if rel.shape != (B, N, 2, 2):
        raise ValueError(f"neighbor_rel must have shape {(B, N, 2, 2)}, got {rel.shape}")
    mask = np.asarray(neighbor_mask)
    if mask.shape != (B, N, 2):
        raise ValueError(f"neighbor_mask must have shape {(B, N, 2)}, got {mask.shape}")
    if mask.dtype != np.bool_:
        # a mask decoded from float observations must be exactly 0 or 1, never "truthy"
        if not np.all((mask == 0) | (mask == 1)):
            raise ValueError("neighbor_mask must be boolean or hold only 0 and 1")
        mask = mask.astype(bool)
    fv = None
    if frame_velocity is not None:
        fv = _finite(frame_velocity, "frame_velocity")
        if fv.shape != (B, N, 2):
            raise ValueError(f"frame_velocity must have shape {(B, N, 2)}, got {fv.shape}")
    if state.dynamics != dynamics:
        raise ValueError(
            f"state was initialised for {state.dynamics!r} robots, step called with {dynamics!r}"
        )

    if dynamics == "point":
        st, u = point_law(
            shape, params, state, pos=own_arr, neighbor_rel=rel, neighbor_mask=mask, dt=dt,
            v_limit=params.v_max, ring=ring,
        )  # fmt: skip
        if fv is not None:  # a moving target: its motion is fed forward
            u = saturate_speed(u + fv, params.v_max)
        if params.point_separation:
            u = _point_separation(u, rel, mask, params.safety_stop, dt)
        st = replace(st, time=state.time + dt, step=state.step + 1, ref_pos=own_arr.copy())
        return st, u

    # unicycle: track the virtual particle p_r[k], then advance it to p_r[k+1]
    p_r = state.ref_pos
    filt_pos, filt_vel, acc = filter_update(state.filt_pos, state.filt_vel, p_r, params.eta, dt)
    u1r, u2r, theta_r = reference_inputs(
        filt_vel, acc, state.theta_r, params.rest_speed, params.u2r_max
    )
    if params.track_reference == "filtered":
        errors = tracking_errors(own_arr, filt_pos, tracked_heading(theta_r, u2r, dt))
    else:  # the raw particle with the filtered heading, as eq. (12) reads literally
        errors = tracking_errors(own_arr, p_r, theta_r)
    cmd = samson_control(errors, u1r, u2r, k1=params.k1, k2=params.k2, k_lat=params.k_lat)
    cmd = saturate_unicycle(cmd, params.v_max, params.w_max)
    if params.safety_distance > 0.0:
        cmd = _separation_monitor(cmd, own_arr[..., 2], rel, mask, params)
    g = None
    if params.governor:  # reference governor: the particle waits for a lagging robot
        # on a moving target the particle runs ahead of the robot by the filter's lag at
        # the frame's speed by design, so the robot's lag is measured from the filtered
        # reference it tracks
        ref = p_r if fv is None else filt_pos
        e = np.linalg.norm(own_arr[..., :2] - ref, axis=-1)  # (B, N)
        span = params.governor_max - params.governor_min
        g = np.clip((params.governor_max - e) / span, 0.0, 1.0)
    st, v_ref = point_law(
        shape, params, state, pos=p_r, neighbor_rel=rel, neighbor_mask=mask, dt=dt,
        v_limit=params.ref_v_max, time_scale=g, ring=ring,
    )  # fmt: skip
    if g is not None:
        v_ref = v_ref * g[..., None]
    if fv is not None:  # the particle moves with the target frame; the governor only
        # slows its motion relative to the frame (a lagging robot on a moving target
        # must not make its reference fall behind the target)
        v_ref = saturate_speed(v_ref + fv, params.ref_v_max)
    st = replace(
        st,
        time=state.time + dt,
        step=state.step + 1,
        ref_pos=p_r + dt * v_ref,
        filt_pos=filt_pos,
        filt_vel=filt_vel,
        theta_r=theta_r,
    )
    return st, cmd
