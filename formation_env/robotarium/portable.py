"""The reference controller in plain numpy, for places where formation_env cannot run.

Why a module of its own: a Robotarium experiment runs with numpy, scipy and the ``rps``
package only (no numba, no torch, no formation_env). ``formation-env robotarium`` copies
this file verbatim next to the experiment's ``main.py``; the tests hold it to the
library's :func:`formation_env.control.controller_step` (the one source of truth of the
law) and to the library's sensing and ring observations, command for command. So this
file must import nothing but numpy and the standard library, and it is a port, not a
variant: every formula mirrors the library function named in its docstring.

What it covers: unicycles (the Robotarium's GRITSbots), a static target, both phase-1
laws (``paper``, ``robust``) and the three phase-2 couplings (``additive``,
``parameter``, ``ring``). A schedule (a switching or moving target) and point robots are
not ported; the exporter refuses those tasks.

Inputs are what a robot of the env would observe, computed here from all poses in
float64: the two nearest neighbours within the sensing radius
(:func:`formation_env.neighbors.two_nearest`) and, on a task with a spacing, the ring's
arc gaps along the curve (:mod:`formation_env.task.spacing`), clipped to the env's
observation bounds. The env rounds observations to float32; this module does not.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.polynomial import chebyshev as _cheb
from numpy.typing import ArrayLike

#: a robot's ring fields: (ahead_error, behind_error, head), each (N,)
Ring = tuple[np.ndarray, np.ndarray, np.ndarray]

__all__ = [
    "PortableShape",
    "PortableController",
    "load_bundle",
    "limit_wheels",
    "sense_neighbors",
    "ring_inputs",
    "wrap_angle",
]

_TWO_PI = 2.0 * math.pi
_EPS = float(np.finfo(np.float64).eps)
#: the distance of an unsensed neighbour slot (formation_env.neighbor_search)
NO_NEIGHBOR_DISTANCE = 1e6
#: below this distance two robots coincide (formation_env.control.coordination)
_COINCIDENCE_EPS = 1e-12
#: cap of the barrier spring factor d_des / d
_BARRIER_CAP = 10.0


def wrap_angle(a: ArrayLike) -> np.ndarray:
    """Angles wrapped to (−π, π] as ``π − ((π − a) mod 2π)`` (dynamics.wrap_heading)."""
    return math.pi - np.mod(math.pi - np.asarray(a, dtype=np.float64), _TWO_PI)


def _saturate_speed(vel: np.ndarray, v_max: float) -> np.ndarray:
    """dynamics.saturate_speed: scale each (vx, vy) down to the norm ``v_max``."""
    speed = np.sqrt(vel[..., 0] * vel[..., 0] + vel[..., 1] * vel[..., 1])
    scale = np.minimum(1.0, v_max / np.maximum(speed, 1e-300))
    return vel * scale[..., None]


class PortableShape:
    """A formation curve: its EFD (eq. 2), its Chebyshev-form IP and its arc table.

    Built from the arrays that the exporter takes from a library
    :class:`formation_env.shapes.Shape` (:func:`load_bundle`), so both evaluate the same
    polynomials.
    """

    def __init__(self, data: Mapping[str, ArrayLike]) -> None:
        self.a0 = float(data["a0"])
        self.c0 = float(data["c0"])
        self.coeffs = np.asarray(data["coeffs"], dtype=np.float64)
        self.coarse = np.asarray(data["coarse"], dtype=np.float64)
        self.ip_center = np.asarray(data["ip_center"], dtype=np.float64)
        self.ip_scale = float(data["ip_scale"])
        self.ip_cheb = np.asarray(data["ip_cheb"], dtype=np.float64)
        self._cheb_du = _cheb.chebder(self.ip_cheb, axis=0)
        self._cheb_dv = _cheb.chebder(self.ip_cheb, axis=1)
        self.perimeter = float(data["perimeter"])
        self.center = np.asarray(data["center"], dtype=np.float64)
        self.arc_s = np.asarray(data["arc_s"], dtype=np.float64)
        self.arc_speed = np.asarray(data["arc_speed"], dtype=np.float64)
        self.arc_step = float(data["arc_step"])
        self.arc_perimeter = float(data["arc_perimeter"])
        m = self.coarse.shape[0]
        nxt = np.roll(self.coarse, -1, axis=0)
        self._spacing = math.sqrt(float(np.max(np.sum((nxt - self.coarse) ** 2, axis=-1))))
        self._h = _TWO_PI / m

    # ------------------------------------------------------------------ EFD
    def efd(self, theta: ArrayLike, order: int = 0) -> np.ndarray:
        """Eq. (2) or its ``order``-th θ-derivative at ``theta (...)``, ``(..., 2)``
        (shapes.efd.efd_evaluate)."""
        theta = np.asarray(theta, dtype=np.float64)
        k = np.arange(1, len(self.coeffs) + 1, dtype=np.float64)
        kt = theta[..., None] * k
        c, s = np.cos(kt), np.sin(kt)
        m = order % 4
        kp = k**order
        if m == 0:
            fc, fs = c, s
        elif m == 1:
            fc, fs = -s, c
        elif m == 2:
            fc, fs = -c, -s
        else:
            fc, fs = s, -c
        fc, fs = fc * kp, fs * kp
        x = fc @ self.coeffs[:, 0] + fs @ self.coeffs[:, 1]
        y = fc @ self.coeffs[:, 2] + fs @ self.coeffs[:, 3]
        if order == 0:
            x, y = x + self.a0, y + self.c0
        return np.stack([x, y], axis=-1)

    # ------------------------------------------------------------------ IP
    def ip_and_gradient(self, xy: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """F ``(...)`` and ∇F ``(..., 2)`` (shapes.kernels.ip_and_gradient_numpy)."""
        xy = np.asarray(xy, dtype=np.float64)
        u = (xy[..., 0] - self.ip_center[0]) / self.ip_scale
        v = (xy[..., 1] - self.ip_center[1]) / self.ip_scale
        f = _cheb.chebval2d(u, v, self.ip_cheb)
        fu = _cheb.chebval2d(u, v, self._cheb_du)
        fv = _cheb.chebval2d(u, v, self._cheb_dv)
        return f, np.stack([fu, fv], axis=-1) / self.ip_scale

    # ------------------------------------------------------------------ closest point
    def _point(self, th: float) -> tuple[float, float, float, float, float, float]:
        """x, y, x', y', x'', y'' at θ (shapes.kernels._efd_point, the same recurrence)."""
        c1, s1 = math.cos(th), math.sin(th)
        ck, sk = 1.0, 0.0
        x, y = self.a0, self.c0
        dx = dy = ddx = ddy = 0.0
        for k in range(1, self.coeffs.shape[0] + 1):
            ck, sk = ck * c1 - sk * s1, sk * c1 + ck * s1
            a, b, c, d = (float(v) for v in self.coeffs[k - 1])
            x += a * ck + b * sk
            y += c * ck + d * sk
            dx += k * (b * ck - a * sk)
            dy += k * (d * ck - c * sk)
            ddx -= k * k * (a * ck + b * sk)
            ddy -= k * k * (c * ck + d * sk)
        return x, y, dx, dy, ddx, ddy

    def _refine(
        self, px: float, py: float, lo: float, hi: float, th: float, max_iter: int
    ) -> tuple[float, float]:
        """Safeguarded Newton on r·x'(θ) = 0 in [lo, hi] (shapes.kernels._refine)."""
        for _ in range(max_iter):
            x, y, dx, dy, ddx, ddy = self._point(th)
            rx, ry = x - px, y - py
            r2 = rx * rx + ry * ry
            g = rx * dx + ry * dy
            h = dx * dx + dy * dy + rx * ddx + ry * ddy
            if g < 0.0:
                lo = th
            else:
                hi = th
            if abs(g) * (hi - lo) <= _EPS * r2 + 1e-30:
                return th, math.sqrt(r2)
            new = th - g / h if h > 0.0 else th - g / (dx * dx + dy * dy)
            if abs(new - th) < 1e-10:
                return th, math.sqrt(r2)
            if not (lo < new < hi):
                new = 0.5 * (lo + hi)
            th = new
        x, y, _, _, _, _ = self._point(th)
        return th, math.sqrt((x - px) ** 2 + (y - py) ** 2)

    def closest(self, xy: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Nearest curve point ``(theta, distance)`` of each of ``xy (M, 2)``
        (shapes.kernels.closest_on_curve: coarse pass, then Newton from every candidate)."""
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        coarse, m, h = self.coarse, self.coarse.shape[0], self._h
        theta = np.empty(p.shape[0])
        dist = np.empty(p.shape[0])
        for q in range(p.shape[0]):
            px, py = float(p[q, 0]), float(p[q, 1])
            d2 = (coarse[:, 0] - px) ** 2 + (coarse[:, 1] - py) ** 2
            margin = math.sqrt(float(d2.min())) + self._spacing
            cand = (d2 <= margin * margin) & (d2 <= np.roll(d2, 1)) & (d2 <= np.roll(d2, -1))
            bt, bd = 0.0, 1e300
            for j in np.nonzero(cand)[0]:
                th0 = j * h
                dm, dj, dp = d2[(j - 1) % m], d2[j], d2[(j + 1) % m]
                den = dm - 2.0 * dj + dp
                t0 = th0 + 0.5 * h * (dm - dp) / den if den > 0.0 else th0
                th, d = self._refine(px, py, th0 - h, th0 + h, t0, 30)
                if d < bd:
                    bd, bt = d, th
            theta[q] = bt % _TWO_PI
            dist[q] = bd
        return theta, dist

    def arc_length(self, theta: ArrayLike) -> np.ndarray:
        """``s(θ mod 2π)`` by cubic Hermite on the arc table (shapes.arclength)."""
        t = np.mod(np.asarray(theta, dtype=np.float64), _TWO_PI)
        h, s, sp = self.arc_step, self.arc_s, self.arc_speed
        u = t / h
        k = np.minimum(u.astype(np.int64), s.shape[0] - 2)
        r = u - k
        r2, r3 = r * r, r * r * r
        v = ((2 * r3 - 3 * r2 + 1) * s[k] + (r3 - 2 * r2 + r) * h * sp[k]
             + (-2 * r3 + 3 * r2) * s[k + 1] + (r3 - r2) * h * sp[k + 1])  # fmt: skip
        return np.where(v >= self.arc_perimeter, v - self.arc_perimeter, v)


# ---------------------------------------------------------------------- observations
def sense_neighbors(pos: ArrayLike, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Two nearest neighbours of each robot, ``(rel (N, 2, 2), mask (N, 2))``.

    formation_env.neighbors.two_nearest: nearest first, ties to the lower index; a slot
    beyond ``radius`` (or missing, N < 3) is unsensed with ``rel`` = 0.
    """
    pos = np.asarray(pos, dtype=np.float64)
    n = pos.shape[0]
    rel = np.zeros((n, 2, 2))
    mask = np.zeros((n, 2), dtype=bool)
    for i in range(n):
        d = np.sqrt(np.sum((pos - pos[i]) ** 2, axis=-1))
        d[i] = np.inf
        order = np.argsort(d, kind="stable")
        for slot in range(min(2, n - 1)):
            j = order[slot]
            if d[j] <= radius:
                rel[i, slot] = pos[j] - pos[i]
                mask[i, slot] = True
    return rel, mask


def ring_inputs(shape: PortableShape, pos: np.ndarray, desired_gap: float, clip: float) -> Ring:
    """The ring fields of each robot: ``(ahead_error, behind_error, head)``, each ``(N,)``.

    formation_env.task.spacing.ring on the arc positions of the robots' closest curve
    points, the errors ``gap − desired_gap`` clipped to ``[−clip, clip]`` (the env's
    observation bounds, 3·arena_half_size).
    """
    theta, _ = shape.closest(pos)
    s = shape.arc_length(theta)
    n = s.shape[0]
    order = np.argsort(s, kind="mergesort")
    ahead = np.empty(n)
    behind = np.empty(n)
    widest, best = 0, -1.0
    for k in range(n):
        i, j = order[k], order[(k + 1) % n]
        g = s[j] - s[i]
        if k == n - 1:
            g += shape.perimeter
        ahead[i] = g
        behind[j] = g
        if g > best:
            best, widest = g, k
    head = np.zeros(n, dtype=bool)
    head[order[widest]] = True
    ahead_e = np.clip(ahead - desired_gap, -clip, clip)
    behind_e = np.clip(behind - desired_gap, -clip, clip)
    return ahead_e, behind_e, head


def limit_wheels(
    dxu: ArrayLike, max_wheel_velocity: float, wheel_radius: float, base_length: float
) -> np.ndarray:
    """Scale each robot's ``(v, w)`` so that both wheel speeds stay within the limit.

    The Robotarium counts an actuator error when a wheel of its differential drive would
    turn faster than ``max_wheel_velocity`` (``rps.robotarium_abc``: ``_uni_to_diff``); its
    ``set_velocities`` clips ``v`` and ``w`` one by one, which does not prevent that.
    Scaling both by one factor keeps the path's curvature.
    """
    dxu = np.array(dxu, dtype=np.float64)
    r, ell = wheel_radius, base_length
    left = (2.0 * dxu[0] - ell * dxu[1]) / (2.0 * r)
    right = (2.0 * dxu[0] + ell * dxu[1]) / (2.0 * r)
    peak = np.maximum(np.abs(left), np.abs(right))
    scale = np.minimum(1.0, max_wheel_velocity / np.maximum(peak, 1e-300))
    return dxu * scale


# ---------------------------------------------------------------------- the law
def _spring_stretch(dist: np.ndarray, d_des: float, model: str) -> np.ndarray:
    lin = dist - d_des
    if model == "linear":
        return lin
    factor = d_des / np.maximum(dist, d_des / _BARRIER_CAP)
    return np.where(lin < 0.0, lin * factor, lin)


def _unit(rel: np.ndarray, dist: np.ndarray) -> np.ndarray:
    ok = dist > _COINCIDENCE_EPS
    return np.where(ok[..., None], rel / np.where(ok, dist, 1.0)[..., None], 0.0)


class PortableController:
    """The analytic reference controller for one swarm of unicycles.

    Args:
        shape: the target curve.
        params: the controller's parameters (the fields of
            :class:`formation_env.control.ControllerParams`), plus the task's ``dt``,
            ``sensing_radius``, ``task_spacing`` (``"even"``, ``"fixed"`` or ``None``),
            ``desired_gap`` and ``ring_clip``.
    """

    def __init__(self, shape: PortableShape, params: Mapping[str, Any]) -> None:
        self.shape = shape
        self.p = dict(params)
        self.dt = float(self.p["dt"])
        self.state = None

    def reset(self, poses: ArrayLike) -> None:
        """Start an episode at ``poses (N, 3)``: the virtual particles sit on the robots."""
        x = np.asarray(poses, dtype=np.float64)
        n = x.shape[0]
        pos = x[:, :2].copy()
        p = self.p
        d_des = p["d_des"] if p["spacing"] == "fixed" else self.shape.perimeter / n
        self.state = {
            "step": 0,
            "d_des": float(d_des),
            "ref_pos": pos,
            "filt_pos": pos.copy(),
            "filt_vel": np.zeros((n, 2)),
            "theta_r": x[:, 2].copy(),
            "in_phase2": np.zeros(n, dtype=bool),
            "phase": np.zeros(n),
            "fallback": np.zeros(n, dtype=bool),
            "check_dist": np.full(n, np.nan),
            "prev_dist": np.full((n, 2), np.nan),
        }

    def observe(self, poses: ArrayLike) -> tuple[np.ndarray, np.ndarray, Ring | None]:
        """What the robots sense at ``poses (N, 3)``: ``(rel, mask, ring)``."""
        pos = np.asarray(poses, dtype=np.float64)[:, :2]
        rel, mask = sense_neighbors(pos, self.p["sensing_radius"])
        ring = None
        if self.p["task_spacing"] is not None:
            ring = ring_inputs(self.shape, pos, self.p["desired_gap"], self.p["ring_clip"])
        return rel, mask, ring

    def step(self, poses: ArrayLike) -> np.ndarray:
        """The commands ``(N, 2)`` = (v, w) for the robots at ``poses (N, 3)``."""
        rel, mask, ring = self.observe(poses)
        return self.step_inputs(poses, rel, mask, ring)

    def step_inputs(
        self, poses: ArrayLike, rel: np.ndarray, mask: np.ndarray, ring: Ring | None
    ) -> np.ndarray:
        """One step from given inputs (formation_env.control.controller_step, unicycle)."""
        own = np.asarray(poses, dtype=np.float64)
        if self.state is None:
            self.reset(own)
        p, st, dt = self.p, self.state, self.dt
        p_r = st["ref_pos"]
        # filter and backward differences, eq. (10)-(11) (tracking.filter_update)
        eta = p["eta"]
        filt_pos = eta * st["filt_pos"] + (1.0 - eta) * p_r
        filt_vel = (filt_pos - st["filt_pos"]) / dt
        acc = (filt_vel - st["filt_vel"]) / dt
        # reference inputs, eq. (9) (tracking.reference_inputs)
        vx, vy = filt_vel[:, 0], filt_vel[:, 1]
        speed2 = vx * vx + vy * vy
        moving = speed2 > p["rest_speed"] * p["rest_speed"]
        theta_r = np.where(moving, np.arctan2(vy, vx), st["theta_r"])
        u1r = vx * np.cos(theta_r) + vy * np.sin(theta_r)
        num = vx * acc[:, 1] - vy * acc[:, 0]
        u2r = np.where(moving, num / np.where(moving, speed2, 1.0), 0.0)
        u2r = np.clip(u2r, -p["u2r_max"], p["u2r_max"])
        if p["track_reference"] == "filtered":
            ref, head_r = filt_pos, wrap_angle(theta_r + 0.5 * dt * u2r)
        else:
            ref, head_r = p_r, theta_r
        # tracking errors and Samson's law, eq. (12)-(15)
        th = own[:, 2]
        c, s = np.cos(th), np.sin(th)
        dx, dy = own[:, 0] - ref[:, 0], own[:, 1] - ref[:, 1]
        e1, e2 = c * dx + s * dy, -s * dx + c * dy
        e3 = wrap_angle(th - head_r)
        u1 = -p["k1"] * e1 + u1r * np.cos(e3)
        u2 = -p["k_lat"] * u1r * np.sinc(e3 / np.pi) * e2 - p["k2"] * e3 + u2r
        cmd = np.stack([np.clip(u1, -p["v_max"], p["v_max"]),
                        np.clip(u2, -p["w_max"], p["w_max"])], axis=-1)  # fmt: skip
        if p["safety_distance"] > 0.0:
            cmd = self._separation(cmd, th, rel, mask)
        g = None
        if p["governor"]:
            e = np.linalg.norm(own[:, :2] - p_r, axis=-1)
            span = p["governor_max"] - p["governor_min"]
            g = np.clip((p["governor_max"] - e) / span, 0.0, 1.0)
        v_ref = self._point_law(p_r, rel, mask, p["ref_v_max"], g, ring)
        if g is not None:
            v_ref = v_ref * g[:, None]
        st["step"] += 1
        st["ref_pos"] = p_r + dt * v_ref
        st["filt_pos"], st["filt_vel"], st["theta_r"] = filt_pos, filt_vel, theta_r
        return cmd

    def _separation(
        self, cmd: np.ndarray, heading: np.ndarray, rel: np.ndarray, mask: np.ndarray
    ) -> np.ndarray:
        """controller._separation_monitor: slow down towards a neighbour ahead."""
        p = self.p
        motion = np.sign(cmd[:, 0])[:, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
        d = np.sqrt(np.sum(rel * rel, axis=-1))
        ahead = np.einsum("nsk,nk->ns", rel, motion) > 0.0
        span = p["safety_distance"] - p["safety_stop"]
        f = np.clip((d - p["safety_stop"]) / span, 0.0, 1.0)
        f = np.where(mask & ahead, f, 1.0).min(axis=-1)
        out = cmd.copy()
        out[:, 0] *= f
        return out

    def _springs(
        self, rel: np.ndarray, mask: np.ndarray, k: np.ndarray, d_des: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """coordination.spring_velocity: ``(u, dist, active)``."""
        p, st = self.p, self.state
        dist = np.sqrt(np.einsum("nsk,nsk->ns", rel, rel))
        active = mask & (dist <= p["sensing_factor"] * d_des)
        unit = _unit(rel, dist)
        stretch = _spring_stretch(dist, d_des, p["spring_model"])
        if p["damping"] > 0.0:
            with np.errstate(invalid="ignore"):
                rate = (dist - st["prev_dist"]) / self.dt
            stretch = stretch + p["damping"] * np.where(np.isfinite(rate), rate, 0.0)
        mag = np.where(active, stretch, 0.0)
        u = np.einsum("ns,nsk->nk", k[:, None] * mag, unit)
        return u, dist, active

    def _closest_velocity(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        theta, dist = self.shape.closest(pos)
        return self.p["lam"] * (self.shape.efd(theta) - pos), dist

    def _robust(
        self,
        pos: np.ndarray,
        u_ip: np.ndarray,
        gnorm: np.ndarray,
        active: np.ndarray,
        v_max: float,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """formation.robust_phase1 (latched fallback to the closest-point law)."""
        p, st = self.p, self.state
        lam, every = p["lam"], int(p["robust_check_every"])
        far = 2.0 * p["switch_distance"]
        u = u_ip.copy()
        fallback = st["fallback"] | (active & (gnorm < p["robust_grad_min"]))
        check_dist = st["check_dist"].copy()
        if st["step"] % every == 0:
            probe = active & ~fallback
            if np.any(probe):
                u_geo, d = self._closest_velocity(pos[probe])
                ui = u_ip[probe]
                cos = np.sum(ui * u_geo, axis=-1) / np.maximum(
                    np.linalg.norm(ui, axis=-1) * np.linalg.norm(u_geo, axis=-1), 1e-300
                )
                prev = check_dist[probe]
                ideal = np.minimum(lam * prev, v_max) * (every * self.dt)
                stalled = np.isfinite(prev) & (prev - d < p["robust_progress"] * ideal) & (d > far)
                wrong = (cos < p["robust_cos_min"]) & (d > far)
                fallback[probe] = fallback[probe] | stalled | wrong
                check_dist[probe] = d
        geo = active & fallback
        if np.any(geo):
            u_geo, d = self._closest_velocity(pos[geo])
            u[geo] = u_geo
            check_dist[geo] = d
        return _saturate_speed(u, v_max), fallback, check_dist

    def _point_law(
        self,
        pos: np.ndarray,
        rel: np.ndarray,
        mask: np.ndarray,
        v_limit: float,
        time_scale: np.ndarray | None,
        ring: Ring | None,
    ) -> np.ndarray:
        """controller.point_law at the virtual particles ``pos (N, 2)``; updates the
        phase flags, parameters, latches and spring lengths, returns the velocity."""
        p, st, shape = self.p, self.state, self.shape
        lam, d_des = p["lam"], st["d_des"]
        F, G = shape.ip_and_gradient(pos)
        gnorm = np.sqrt(np.sum(G * G, axis=-1))
        in_p2 = st["in_phase2"].copy()
        phase = st["phase"].copy()
        est = np.abs(F) / np.sqrt(gnorm * gnorm + p["grad_eps"] ** 2)
        cand = ~in_p2 & (est < 3.0 * p["switch_distance"])
        if np.any(cand):
            theta_c, d_c = shape.closest(pos[cand])
            hit = d_c <= p["switch_distance"]
            idx = np.nonzero(cand)[0][hit]
            in_p2[idx] = True
            phase[idx] = theta_c[hit]
        near = in_p2 | (np.abs(F) < p["k_switch_distance"])
        k = np.where(near, p["k_near"], p["k_far"])
        u_coord, dist, active = self._springs(rel, mask, k, d_des)
        p1 = ~in_p2
        g2 = np.sum(G * G, axis=-1)
        u_ip = _saturate_speed((-lam * F / (g2 + p["grad_eps"] ** 2))[:, None] * G, v_limit)
        fallback, check_dist = st["fallback"], st["check_dist"]
        if p["phase1_law"] == "robust":
            u_form1, fallback, check_dist = self._robust(pos, u_ip, gnorm, p1, v_limit)
        else:
            u_form1 = u_ip
        u = u_form1 + u_coord
        if np.any(in_p2):
            u, phase = self._phase2(
                u, u_coord, pos, rel, active, dist, k, in_p2, phase, time_scale, ring
            )
        u = _saturate_speed(u, v_limit)
        st["in_phase2"], st["phase"] = in_p2, phase
        st["fallback"], st["check_dist"] = fallback, check_dist
        st["prev_dist"] = np.where(mask, dist, np.nan)
        return u

    def _phase2(
        self,
        u: np.ndarray,
        u_coord: np.ndarray,
        pos: np.ndarray,
        rel: np.ndarray,
        active: np.ndarray,
        dist: np.ndarray,
        k: np.ndarray,
        in_p2: np.ndarray,
        phase: np.ndarray,
        time_scale: np.ndarray | None,
        ring: Ring | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (26)-(31) for the robots on the curve, with the task's coupling."""
        p, shape, dt, d_des = self.p, self.shape, self.dt, self.state["d_des"]
        model = p["spring_model"]
        ph, p2_pos = phase[in_p2], pos[in_p2]
        tangent = shape.efd(ph, 1)
        speed = np.sqrt(np.sum(tangent * tangent, axis=-1))
        t_hat = tangent / np.maximum(speed, 1e-12)[:, None]
        if p["phase2_clock"] == "arc_length":
            rate = p["omega"] * (shape.perimeter / _TWO_PI) / np.maximum(speed, 1e-12)
        else:
            rate = np.full(ph.shape, p["omega"])
        coupling = p["phase2_coupling"]
        rel2, act2, dist2, k2 = rel[in_p2], active[in_p2], dist[in_p2], k[in_p2]
        if coupling in ("ring", "parameter"):
            if coupling == "ring":
                if ring is None:
                    raise ValueError("phase2_coupling='ring' needs the ring inputs")
                ahead_e, behind_e, head = (np.asarray(a)[in_p2] for a in ring)
                base = p["omega"] * shape.perimeter / _TWO_PI
                if p["ring_spacing"] == "even":
                    e = 0.5 * (ahead_e - behind_e)
                else:
                    e = np.where(head, -behind_e, ahead_e)
                arc_rate = np.clip(base + p["ring_gain"] * e, 0.0, base + p["ring_max_extra"])
                rate = arc_rate / np.maximum(speed, 1e-12)
                on_curve = np.zeros(act2.shape, dtype=bool)
            else:
                Fn, Gn = shape.ip_and_gradient(p2_pos[:, None, :] + rel2)
                est_n = np.abs(Fn) / np.sqrt(np.sum(Gn * Gn, axis=-1) + p["grad_eps"] ** 2)
                on_curve = est_n <= 2.0 * p["switch_distance"]
            # coordination.curve_spring_velocity with chain_springs
            s = np.einsum("msk,mk->ms", rel2, t_hat)
            same = act2[:, 0] & act2[:, 1] & (np.sign(s[:, 0]) == np.sign(s[:, 1]))
            acting = act2.copy()
            acting[:, 1] &= ~same
            stretch = _spring_stretch(dist2, d_des, model)
            stretch = np.where(on_curve, stretch, np.minimum(stretch, 0.0))
            cos = s / np.maximum(dist2, _COINCIDENCE_EPS)
            mag = np.where(acting, stretch * cos, 0.0)
            u_t = np.sum(k2[:, None] * mag, axis=-1)[:, None] * t_hat
            t2 = np.sum(tangent * tangent, axis=-1)
            rate = rate + np.sum(tangent * u_t, axis=-1) / np.maximum(t2, 1e-12)
            v2 = self._track(ph, rate, p2_pos)
            # coordination.compressed_normal_velocity
            comp = np.where(act2, np.minimum(_spring_stretch(dist2, d_des, model), 0.0), 0.0)
            un = np.einsum("ms,msk->mk", k2[:, None] * comp, _unit(rel2, dist2))
            v2 = v2 + (un - np.sum(un * t_hat, axis=-1, keepdims=True) * t_hat)
        else:  # the printed law: eq. (31) plus the full spring force
            v2 = self._track(ph, rate, p2_pos) + u_coord[in_p2]
        u = u.copy()
        u[in_p2] = v2
        scale = 1.0 if time_scale is None else time_scale[in_p2]
        phase = phase.copy()
        phase[in_p2] = ph + rate * dt * scale
        return u, phase

    def _track(self, ph: np.ndarray, rate: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """formation.phase2_velocity: λ(x*(φ) − p) plus the secant feed-forward."""
        target = self.shape.efd(ph)
        ahead = self.shape.efd(ph + rate * self.dt)
        return self.p["lam"] * (target - pos) + (ahead - target) / self.dt


def load_bundle(path: str) -> tuple[PortableShape, dict[str, Any], dict[str, Any]]:
    """``(shape, params, meta)`` from the exporter's ``.npz`` (arrays and a JSON header)."""
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    header = json.loads(str(arrays.pop("header_json")))
    return PortableShape(arrays), header["params"], header["meta"]
