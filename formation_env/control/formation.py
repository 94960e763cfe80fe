"""Formation control: phase 1 (IP potential, eq. (19)-(25)) and phase 2 (EFD, eq. (26)-(31)).

Phase 1 drives the algebraic distance ``F(x, y)`` of eq. (19) to zero exponentially,
``Ḟ = −λF`` (eq. (20)-(21)). The one equation ``∇F · u = −λF`` has infinitely many
solutions; the paper takes the minimum-norm one, eq. (25), ``u = −λ F ∇F / ‖∇F‖²``. That
divides by zero at every critical point of F, so we use the Tikhonov-regularised
pseudo-inverse ``u = −λ F ∇F / (‖∇F‖² + ε²)`` (identical where ‖∇F‖ ≫ ε, bounded
everywhere, 0 at a critical point), then saturate the speed.

The printed law has traps: F can have local extrema off the curve, where the flow stops
(errata; each shape's basin is in docs/paper.md, the basin study). The *robust* mode
(ours) keeps the IP law while it behaves and falls back, per robot and latched until the
robot reaches the curve, to the geometric law ``u = λ (x*(θ_c) − p)`` towards the
closest curve point ``θ_c = shape.closest(p)`` — the same exponential decay, but of the
true distance, which has no spurious minima. A robot falls back when

* ``‖∇F‖`` is below ``robust_grad_min`` (near a critical point: the IP direction is noise);
* at a periodic cross-check (every ``robust_check_every`` steps, so ``closest`` is not
  needed every step for healthy robots), the IP direction makes a cosine below
  ``robust_cos_min`` with the direction to the closest point (wrong side, F's sign
  inconsistent with the geometry, or a saddle); or
* the true distance did not shrink by at least ``robust_progress`` of what the ideal law
  would achieve over the window (``min(λ d, v_max)`` per second): a stall.

Phase 2 tracks the EFD point of the robot's own parameter, eq. (31),
``u = λ (x*(φ_i) − p_i) + ẋ*`` with ``φ_i(t_switch) = θ_i = shape.closest(p_i)`` and
``φ̇_i = ω``. The feed-forward ``ẋ*`` is taken as the secant
``(x*(φ_i + φ̇_i·dt) − x*(φ_i)) / dt``: for a zero-order-hold point robot this makes the
sampled error obey ``e[k+1] = (1 − λ dt) e[k]`` exactly, the discrete form of eq. (28).
In ``"parameter"`` coupling (ours) the spring's tangential component moves φ_i:
``φ̇_i = ω + (t̂ · u_coord) / ‖x*'(φ_i)‖``; see :mod:`formation_env.control.controller`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env.dynamics import saturate_speed

__all__ = [
    "ip_velocity",
    "closest_point_velocity",
    "phase2_velocity",
    "robust_phase1",
    "ring_speed",
    "tangent_rate",
]


def ip_velocity(
    F: NDArray[np.float64], G: NDArray[np.float64], lam: float, grad_eps: float
) -> NDArray[np.float64]:
    """Regularised minimum-norm solution of eq. (24)-(25).

    Args:
        F: algebraic distance ``(...)``.
        G: gradient ∇F ``(..., 2)``.
        lam: λ of eq. (20).
        grad_eps: ε of the regularisation ``‖∇F‖² + ε²``.

    Returns:
        ``−λ F ∇F / (‖∇F‖² + ε²)``, ``(..., 2)`` (not yet saturated).
    """
    g2 = np.sum(G * G, axis=-1)  # (...)
    return (-lam * F / (g2 + grad_eps * grad_eps))[..., None] * G


def closest_point_velocity(
    shape: Any, pos: NDArray[np.float64], lam: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Geometric phase-1 law towards the closest point of the EFD curve.

    Args:
        shape: a :class:`formation_env.shapes.Shape` (``closest``, ``efd``).
        pos: positions ``(M, 2)``.
        lam: λ.

    Returns:
        ``(u, theta, dist)``: ``λ (x*(θ_c) − p)`` ``(M, 2)``, the closest parameter ``(M,)``
        and the distance ``(M,)``.
    """
    theta, dist = shape.closest(pos)
    target = shape.efd(theta)  # (M, 2)
    return lam * (target - pos), np.asarray(theta, dtype=np.float64), np.asarray(dist)


def tangent_rate(tangent: NDArray[np.float64], u_coord: NDArray[np.float64]) -> NDArray[np.float64]:
    """Parameter rate that moves the target along the curve by the spring's tangential part.

    Args:
        tangent: ``dx*/dθ`` at the robot's parameter ``(..., 2)``.
        u_coord: spring velocity ``(..., 2)``.

    Returns:
        ``(x*' · u_coord) / ‖x*'‖²`` ``(...)``: the θ-rate whose curve velocity equals the
        tangential projection of ``u_coord``.
    """
    t2 = np.sum(tangent * tangent, axis=-1)
    return np.sum(tangent * u_coord, axis=-1) / np.maximum(t2, 1e-12)


def ring_speed(
    base: float,
    ahead_error: NDArray[np.float64],
    behind_error: NDArray[np.float64],
    head: NDArray[np.bool_],
    *,
    spacing: str,
    gain: float,
    max_extra: float,
) -> NDArray[np.float64]:
    """The ring law (ours): each robot's speed along the curve from its two arc gaps.

    ``"even"`` is the ring Laplacian of cyclic pursuit (Marshall, Broucke & Francis 2004):
    ``ṡ_i = v₀ + k·(e_ahead − e_behind)/2`` with ``e = gap − P/N``. The gaps then obey
    ``ġ = −(k/2)·L g`` with L the ring Laplacian: they converge to P/N keeping the cyclic
    order, the slowest mode at the rate ``(k/2)·2(1 − cos 2π/N) ≈ k·2π²/N²``.
    ``"fixed"`` makes one chain, a cascade behind a waiting head: every robot but the
    head closes up on the robot ahead, ``ṡ_i = v₀ + k·e_ahead``, and the head (the robot
    in front of the largest gap, the chain's break) waits for its follower,
    ``ṡ_head = v₀ − k·e_behind``. Each link's error follows the one ahead through a
    first-order lag (string stable), so assembly time grows about linearly in N (a path
    Laplacian, tried first, grows as N² and formed no 12- or 24-robot chain in 60 s).

    The speed is clipped to ``[0, v₀ + max_extra]``: robots never reverse along the curve
    (a unicycle would have to turn round) and never outrun their tracking.

    Args:
        base: v₀, the formation's common speed along the curve (ω·L/2π).
        ahead_error: ``(M,)`` gap ahead minus the desired gap.
        behind_error: ``(M,)`` gap behind minus the desired gap.
        head: ``(M,)`` the robot whose gap ahead is the swarm's largest.
        spacing: ``"even"`` or ``"fixed"``.
        gain: k (1/s).
        max_extra: the largest speed above v₀.

    Returns:
        The arc speed ``ṡ_i`` of each robot's target ``(M,)``.
    """
    if spacing == "even":
        e = 0.5 * (ahead_error - behind_error)
    else:  # followers close up on the robot ahead; the head waits for its follower
        e = np.where(head, -behind_error, ahead_error)
    return np.clip(base + gain * e, 0.0, base + max_extra)


def phase2_velocity(
    shape: Any,
    phase: NDArray[np.float64],
    phase_rate: NDArray[np.float64],
    pos: NDArray[np.float64],
    *,
    lam: float,
    dt: float,
) -> NDArray[np.float64]:
    """Eq. (31): exponential tracking of ``x*(φ)`` with a sampled-data feed-forward.

    Args:
        shape: the formation shape.
        phase: φ_i of each robot ``(M,)``.
        phase_rate: φ̇_i ``(M,)`` (ω plus the spring's tangential share).
        pos: positions ``(M, 2)``.
        lam: λ of eq. (28).
        dt: control period, for the secant feed-forward.

    Returns:
        The velocity ``(M, 2)``.
    """
    target = shape.efd(phase)  # (M, 2)
    ahead = shape.efd(phase + phase_rate * dt)  # (M, 2)
    return lam * (target - pos) + (ahead - target) / dt


def robust_phase1(
    shape: Any,
    pos: NDArray[np.float64],
    u_ip: NDArray[np.float64],
    grad_norm: NDArray[np.float64],
    active: NDArray[np.bool_],
    *,
    fallback: NDArray[np.bool_],
    check_dist: NDArray[np.float64],
    check_now: bool,
    lam: float,
    v_max: float,
    window: float,
    grad_min: float,
    cos_min: float,
    progress: float,
    far_distance: float,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
    """Robust phase-1 law: IP while it behaves, closest-point direction where it does not.

    The latches and the thresholds are keyword-only: eight numbers and flags in a row are
    easy to pass in the wrong order.

    Args:
        shape: the formation shape.
        pos: positions ``(B, N, 2)``.
        u_ip: the regularised IP velocity ``(B, N, 2)``.
        grad_norm: ``‖∇F‖`` ``(B, N)``.
        active: robots in phase 1 ``(B, N)``.
        fallback: robots already latched to the geometric law ``(B, N)``.
        check_dist: distance at the last cross-check ``(B, N)`` (NaN = none yet).
        check_now: whether this step is a cross-check step.
        lam: λ.
        v_max: the speed limit (ideal progress is ``min(λ d, v_max)``).
        window: seconds between cross-checks.
        grad_min: fall back below this ``‖∇F‖``.
        cos_min: fall back below this cosine between IP and closest-point directions.
        progress: required fraction of the ideal progress over a window.
        far_distance: only robots farther than this from the curve can be judged stalled
            (near the curve the approach is legitimately slow in absolute terms).

    Returns:
        ``(u_form, fallback, check_dist)`` updated, ``u_form`` ``(B, N, 2)``.
    """
    u = u_ip.copy()
    fallback = fallback | (active & (grad_norm < grad_min))
    check_dist = check_dist.copy()
    if check_now:
        probe = active & ~fallback
        if np.any(probe):
            p = pos[probe]  # (M, 2)
            u_geo, _, d = closest_point_velocity(shape, p, lam)
            ui = u_ip[probe]
            cos = np.sum(ui * u_geo, axis=-1) / np.maximum(
                np.linalg.norm(ui, axis=-1) * np.linalg.norm(u_geo, axis=-1), 1e-300
            )
            prev = check_dist[probe]
            ideal = np.minimum(lam * prev, v_max) * window
            stalled = np.isfinite(prev) & (prev - d < progress * ideal) & (d > far_distance)
            wrong = (cos < cos_min) & (d > far_distance)
            bad = stalled | wrong
            fb = fallback[probe]
            fallback[probe] = fb | bad
            check_dist[probe] = d
    geo = active & fallback
    if np.any(geo):
        u_geo, _, d = closest_point_velocity(shape, pos[geo], lam)
        u[geo] = u_geo
        check_dist[geo] = d
    return saturate_speed(u, v_max), fallback, check_dist
