"""The barrier filter's constants, and the radius within which robots constrain each other.

Why a module of its own, without numba: the task config validates a filter's settings
(its interaction radius must be sensed) when it is built, and building a config must not
load the compiled code (see :mod:`formation_env.limits`).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

__all__ = [
    "SAFETY_FILTERS",
    "DEFAULT_SAFETY_GAIN",
    "BarrierParams",
    "barrier_params",
    "interaction_radius",
    "check_safety_settings",
]

#: the filters a task config accepts as ``safety_filter`` (``None``: no filter)
SAFETY_FILTERS: tuple[str, ...] = ("barrier",)
#: share of a pair's remaining slack (distance − safety distance) that the steering stage
#: lets one step consume: 1 would allow touching the boundary in one step; 0.5 halves the
#: slack at most per step, a geometric approach (the discrete-time barrier ``h' ≥ (1−γ)h``)
DEFAULT_SAFETY_GAIN: float = 0.5


class BarrierParams(NamedTuple):
    """The constants of :func:`formation_env.safety.barrier_filter` (build them with
    :func:`barrier_params`).

    Attributes:
        safety_distance: D, the smallest centre distance the filter lets a pair reach.
        gain: γ ∈ (0, 1], the steering stage's barrier rate (:data:`DEFAULT_SAFETY_GAIN`).
        projection_distance: l, the point ahead of a unicycle's axle that the steering
            stage moves as a single integrator (the Robotarium's projection; 0 for points).
        dt: the control period; v_max, w_max: the actuator limits (also the action scale).
        arena_half_size: robots must stay in ``[−A, A]²``.
        unicycle: the robot model (else point robots).
        reach: robots farther apart than this cannot constrain each other within one
            step (:func:`interaction_radius`); each robot considers those within it.
    """

    safety_distance: float
    gain: float
    projection_distance: float
    dt: float
    v_max: float
    w_max: float
    arena_half_size: float
    unicycle: bool
    reach: float


def interaction_radius(
    safety_distance: float, projection_distance: float, dt: float, v_max: float, w_max: float
) -> float:
    """The distance within which a robot considers the others.

    A robot's projection point moves at most ``dt·(v_max + l·w_max)`` in a step, and sits
    ``l`` from its axle, so two robots whose axles are farther apart than
    ``D + 2l + 2·dt·(v_max + l·w_max)`` cannot bring their points ahead (nor, a fortiori,
    their axles, which need ``D + 2·dt·v_max``) into contact within one step. The
    certificate's guarantee needs exactly the robots within ``D + 2·dt·v_max``; the
    steering stage uses the pairs within this radius (beyond it a pair's barrier could
    bind only at a rate γ < 1, weakly, and is left to later steps). A robot must sense
    everyone within it: the task config refuses a filter whose radius exceeds the
    sensing radius.
    """
    l = projection_distance
    return safety_distance + 2.0 * l + 2.0 * dt * (v_max + l * w_max)


def _settings(config: Any) -> tuple[float, float, float]:
    """``(D, γ, l)`` of a config with a filter: its safety distance (default two robot
    radii, bodies touching), gain and projection distance (the robot radius for
    unicycles, so that the point ahead stays on the body, as on the Robotarium)."""
    radius = float(config.limits.radius)
    distance = config.safety_distance
    distance = 2.0 * radius if distance is None else float(distance)
    projection = radius if config.dynamics == "unicycle" else 0.0
    return distance, float(config.safety_gain), projection


def check_safety_settings(config: Any) -> None:
    """Refuse filter settings that cannot give the filter's guarantee.

    Raises:
        ValueError: an unknown filter; a safety distance that is not positive or not below
            ``d_des`` (the formation itself would break it); a gain outside (0, 1]; or an
            interaction radius beyond the sensing radius (a robot could not see a
            neighbour it must avoid).
    """
    kind = config.safety_filter
    if kind is None:
        return
    if not isinstance(kind, str) or kind not in SAFETY_FILTERS:
        raise ValueError(
            f"safety_filter must be one of {list(SAFETY_FILTERS)} or None, got {kind!r}"
        )
    distance, gain, projection = _settings(config)
    if not (math.isfinite(distance) and distance > 0.0):
        raise ValueError(f"safety_distance must be finite and > 0, got {distance!r}")
    if distance >= config.d_des:
        raise ValueError(
            f"safety_distance ({distance:g}) must be below d_des ({config.d_des:g}): robots "
            "at the desired spacing would break it"
        )
    if not (math.isfinite(gain) and 0.0 < gain <= 1.0):
        raise ValueError(f"safety_gain must lie in (0, 1], got {gain!r}")
    v_max, w_max = float(config.limits.v_max), float(config.limits.w_max)
    reach = interaction_radius(distance, projection, float(config.dt), v_max, w_max)
    if reach > config.sensing_radius:
        raise ValueError(
            f"the barrier filter's interaction radius D + 2l + 2·dt·(v_max + l·w_max) = "
            f"{reach:.4g} exceeds sensing_radius ({config.sensing_radius:g}): a robot must "
            "sense every neighbour it could reach in one step"
        )


def barrier_params(config: Any) -> BarrierParams:
    """The :class:`BarrierParams` of a task config with ``safety_filter="barrier"``
    (validated by :func:`check_safety_settings`)."""
    check_safety_settings(config)
    distance, gain, projection = _settings(config)
    v_max, w_max = float(config.limits.v_max), float(config.limits.w_max)
    return BarrierParams(
        safety_distance=distance,
        gain=gain,
        projection_distance=projection,
        dt=float(config.dt),
        v_max=v_max,
        w_max=w_max,
        arena_half_size=float(config.arena_half_size),
        unicycle=config.dynamics == "unicycle",
        reach=interaction_radius(distance, projection, float(config.dt), v_max, w_max),
    )
