"""All parameters of the analytic formation controller, in one frozen dataclass.

Every number that shapes the controller's behaviour lives in :class:`ControllerParams`,
with the paper's value where the paper gives one (section 5: λ = 3, d_des = 0.1, k = 2 far
from the curve and 1 near it, 0.8 ≤ η ≤ 0.95) and a documented choice of ours where it
does not (spring cut-off, switching distances, unicycle gains, limits, ω). The instance is
immutable and hashable, so it can be shared by every swarm of a batch and by the
environments without defensive copies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, Literal

from formation_env.limits import DEFAULT_V_MAX, DEFAULT_W_MAX

__all__ = [
    "ControllerParams",
    "PHASE1_LAWS",
    "PHASE2_COUPLINGS",
    "SPACINGS",
    "SPRING_MODELS",
    "desired_spacing",
]

PHASE1_LAWS = ("paper", "robust")
PHASE2_COUPLINGS = ("additive", "parameter", "ring")
SPACINGS = ("fixed", "even")
SPRING_MODELS = ("linear", "barrier")


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of the formation controller (sections 3-5 of the paper).

    Attributes:
        lam: λ, rate of the exponential decay of the formation error in both phases,
            eq. (20) and (28). Paper: 3.
        d_des: desired spring length / inter-robot distance, eq. (18). Paper: 0.1.
        spacing: ``"fixed"`` uses ``d_des``; ``"even"`` uses ``perimeter / N`` so that N
            robots share the whole curve (our addition, see :func:`desired_spacing`).
        k_far: spring constant far from the curve. Paper: 2.
        k_near: spring constant near the curve (and in phase 2). Paper: 1.
        k_switch_distance: a robot counts as *near* when ``|F| <`` this (F is normalised to
            a first-order signed distance). Ours: 0.25.
        sensing_factor: springs are switched off beyond ``sensing_factor · d_des`` (the
            paper's unspecified threshold, section 4.1). Ours: 3, so that a chain whose
            gaps opened to ~2 d_des while landing still pulls itself together (at 1.5 it
            can split for good: docs/paper.md, the cut-off).
        spring_model: ``"linear"`` is eq. (18); ``"barrier"`` (ours, default) stiffens a
            compressed spring by ``d_des / d`` (see :mod:`formation_env.control.coordination`).
        damping: optional damping gain on the rate of change of each spring's length
            (section 4.1 suggests a damper). Ours: 0 (off).
        grad_eps: ε of the regularised minimum-norm solution of eq. (25):
            ``u = −λ F ∇F / (‖∇F‖² + ε²)``. Ours: 1e-2 (gradient is ~1 on the curve).
        v_max: speed limit of the point-particle law and of the robots' linear actuator
            (|u1| of a unicycle). Ours: :data:`~formation_env.limits.DEFAULT_V_MAX`.
        w_max: angular-rate limit of a unicycle.
            Ours: :data:`~formation_env.limits.DEFAULT_W_MAX`.
        ref_v_max: speed limit of the *virtual reference particle* of a unicycle (section
            4.4). Below ``v_max`` so the real robot can catch up with it. Ours: 0.7.
        switch_distance: a robot enters phase 2 once its distance to the curve (from
            ``shape.closest``) is at most this. Ours: 0.02.
        omega: ω, the rate of the phase-2 parameter in eq. (26), rad/s (positive =
            counter-clockwise); θ is normalised arc length (eq. (3)), so robots travel at
            ``ω·L/(2π)``. Ours: 0.15, i.e. 0.19 units/s on the star, whose tightest bend
            (radius ≈ 0.1) then needs 1.9 of the 3 rad/s available; at 0.25 it would need
            3.2 rad/s > w_max and the governor has to slow unicycles in the bends.
        phase2_coupling: ``"additive"`` is the printed law: eq. (31) plus the full spring
            force of eq. (18). ``"parameter"`` (ours, default) lets the tangential component
            of the chain springs (nearest neighbour ahead and behind) advance or retard the
            robot's own parameter θ_i; of the normal component only the push of compressed
            springs is kept. The spacing equilibrium then lies on the curve instead of
            fighting the target. ``"ring"`` (ours, the reference policy's default on the
            tasks with a spacing): the parameter advances at the ring law's arc speed
            (:func:`~formation_env.control.formation.ring_speed`), from the arc gaps to the
            robots ahead and behind along the curve that the env's ring observations
            give; springs then only push (compressed springs, collision avoidance).
        phase2_clock: ``"arc_length"`` (default): θ of eq. (26) is the normalised arc length
            of eq. (3), so ``φ̇_i = ω·(L/2π)/‖x*'(φ_i)‖`` and robots travel at ``ω·L/(2π)``
            even where the EFD is not arc-length exact (the library ellipse is the classic
            (a cos θ, b sin θ)). ``"parameter"``: ``φ̇_i = ω`` in the EFD's own parameter;
            on the ellipse the chain then breathes with ‖x*'‖ and the springs lag
            (docs/paper.md, ω in eq. (26)).
        phase1_law: ``"paper"``: eq. (25), regularised and saturated. ``"robust"`` (ours):
            the same law while it behaves, and the EFD closest-point direction where it
            stalls or is trapped (see :mod:`formation_env.control.formation`).
        robust_check_every: robust mode cross-checks the IP direction against
            ``shape.closest`` every this many steps. Ours: 5.
        robust_grad_min: robust mode falls back where ``‖∇F‖`` is below this. Ours: 0.05.
        robust_cos_min: robust mode falls back where the IP direction makes a cosine below
            this with the direction to the closest curve point. Ours: 0.2.
        robust_progress: robust mode falls back where the true distance shrank by less
            than this fraction of the ideal progress ``min(λ d, v_max) · window`` over one
            check window (a stall). Ours: 0.05.
        track_reference: ``"filtered"`` (default): the unicycle tracks the filtered
            particle with a half-sample heading lead (see
            :mod:`formation_env.control.tracking`). ``"raw"``: the raw particle with the
            filtered heading, eq. (12) read literally, which leaves a steady lateral
            error on every bend (docs/paper.md, tracking the raw particle).
        eta: η of the low-pass filter, eq. (10). Paper: 0.8 ≤ η ≤ 0.95; ours 0.8 (least lag).
        k1: Samson's longitudinal gain, eq. (15). Ours: 3.
        k2: Samson's heading gain, eq. (15). Ours: 4.
        k_lat: gain of the lateral term ``k_lat · u1r · sinc(e3) · e2`` that the printed
            eq. (15) lost (errata). Ours: 16.
        rest_speed: below this filtered reference speed θ_r is held (eq. (9) undefined).
            Ours: 1e-3.
        u2r_max: clamp of the feed-forward angular rate u2r from eq. (9). Ours: 2·w_max.
        ring_spacing: the spacing of the ring law: ``"even"`` or ``"fixed"`` (set from the
            task by the reference policy).
        ring_gain: k of the ring law, 1/s. Ours: 4: lower gains form long chains more
            slowly (docs/formation.md, Ablation).
        ring_max_extra: the ring law's largest speed above the common ω·L/2π along the
            curve. Ours: 0.45 units/s, so the top speed 0.64 stays under ``ref_v_max``.
        point_separation: point robots only (ours, on for the formation tasks): the speed
            towards a sensed neighbour is capped at ``(d − safety_stop) / (2·dt)``, a
            discrete-time barrier. Without it, many point robots converging onto the curve
            come too close (docs/formation.md, the ring law's parameters).
        governor: unicycles only (ours): a reference governor slows the virtual particle
            (and its phase-2 clock) while the robot lags it: the particle runs at full speed
            while the tracking error is below ``governor_min`` and stops at
            ``governor_max``, linearly between. Without it, robots that start with random
            headings turn around in a tight group and come too close (docs/paper.md,
            unicycles that start in a tight group).
        governor_min: tracking error up to which the reference runs at full speed. Ours: 0.02.
        governor_max: tracking error at which the reference waits. Ours: 0.1.
        safety_distance: unicycles only (ours): speed-and-separation monitoring slows
            ``u1`` while a sensed neighbour ahead is closer than this; 0 disables it.
            Ours: 0.05 (half of d_des).
        safety_stop: distance at which a unicycle stops driving towards a neighbour.
            Ours: 0.035 (the acceptance clearance is 0.03).
    """

    lam: float = 3.0
    d_des: float = 0.1
    spacing: Literal["fixed", "even"] = "fixed"
    k_far: float = 2.0
    k_near: float = 1.0
    k_switch_distance: float = 0.25
    sensing_factor: float = 3.0
    spring_model: Literal["linear", "barrier"] = "barrier"
    damping: float = 0.0
    grad_eps: float = 1e-2
    v_max: float = DEFAULT_V_MAX
    w_max: float = DEFAULT_W_MAX
    ref_v_max: float = 0.7
    switch_distance: float = 0.02
    omega: float = 0.15
    phase2_coupling: Literal["additive", "parameter"] = "parameter"
    phase2_clock: Literal["arc_length", "parameter"] = "arc_length"
    phase1_law: Literal["paper", "robust"] = "paper"
    robust_check_every: int = 5
    robust_grad_min: float = 0.05
    robust_cos_min: float = 0.2
    robust_progress: float = 0.05
    track_reference: Literal["filtered", "raw"] = "filtered"
    eta: float = 0.8
    k1: float = 3.0
    k2: float = 4.0
    k_lat: float = 16.0
    rest_speed: float = 1e-3
    u2r_max: float = 2.0 * DEFAULT_W_MAX
    ring_spacing: Literal["even", "fixed"] = "even"
    ring_gain: float = 4.0
    ring_max_extra: float = 0.45
    point_separation: bool = False
    governor: bool = True
    governor_min: float = 0.02
    governor_max: float = 0.1
    safety_distance: float = 0.05
    safety_stop: float = 0.035

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float | int) and not isinstance(value, bool):
                if not math.isfinite(float(value)):
                    raise ValueError(f"ControllerParams.{f.name} must be finite, got {value!r}")
        positive = (
            "lam", "d_des", "k_far", "k_near", "k_switch_distance", "sensing_factor",
            "grad_eps", "v_max", "w_max", "ref_v_max", "switch_distance", "k1", "k2",
            "k_lat", "rest_speed", "u2r_max", "ring_gain", "ring_max_extra",
        )  # fmt: skip
        for name in positive:
            if getattr(self, name) <= 0:
                value = getattr(self, name)
                raise ValueError(f"ControllerParams.{name} must be > 0, got {value!r}")
        if self.damping < 0:
            raise ValueError(f"ControllerParams.damping must be >= 0, got {self.damping!r}")
        if not 0.0 <= self.eta < 1.0:
            raise ValueError(f"ControllerParams.eta must lie in [0, 1), got {self.eta!r}")
        if self.spacing not in SPACINGS:
            raise ValueError(f"unknown spacing {self.spacing!r}; use one of {SPACINGS}")
        if self.ring_spacing not in SPACINGS:
            raise ValueError(f"unknown ring_spacing {self.ring_spacing!r}; use one of {SPACINGS}")
        if self.phase1_law not in PHASE1_LAWS:
            raise ValueError(f"unknown phase1_law {self.phase1_law!r}; use one of {PHASE1_LAWS}")
        if self.phase2_clock not in ("arc_length", "parameter"):
            raise ValueError(
                f"unknown phase2_clock {self.phase2_clock!r}; use 'arc_length' or 'parameter'"
            )
        if self.track_reference not in ("filtered", "raw"):
            raise ValueError(
                f"unknown track_reference {self.track_reference!r}; use 'filtered' or 'raw'"
            )
        if self.spring_model not in SPRING_MODELS:
            raise ValueError(
                f"unknown spring_model {self.spring_model!r}; use one of {SPRING_MODELS}"
            )
        if not 0.0 <= self.governor_min < self.governor_max:
            raise ValueError(
                f"need 0 <= governor_min < governor_max, got {self.governor_min!r}, "
                f"{self.governor_max!r}"
            )
        if self.safety_distance != 0.0 and not 0.0 <= self.safety_stop < self.safety_distance:
            raise ValueError(
                f"need 0 <= safety_stop < safety_distance (or safety_distance = 0), got "
                f"{self.safety_stop!r}, {self.safety_distance!r}"
            )
        if self.safety_distance < 0.0:
            raise ValueError(f"safety_distance must be >= 0, got {self.safety_distance!r}")
        if self.phase2_coupling not in PHASE2_COUPLINGS:
            raise ValueError(
                f"unknown phase2_coupling {self.phase2_coupling!r}; use one of {PHASE2_COUPLINGS}"
            )
        if int(self.robust_check_every) != self.robust_check_every or self.robust_check_every < 1:
            raise ValueError(
                f"ControllerParams.robust_check_every must be an integer >= 1, "
                f"got {self.robust_check_every!r}"
            )
        if not -1.0 <= self.robust_cos_min <= 1.0:
            raise ValueError(f"robust_cos_min must lie in [-1, 1], got {self.robust_cos_min!r}")
        if not 0.0 <= self.robust_progress < 1.0:
            raise ValueError(f"robust_progress must lie in [0, 1), got {self.robust_progress!r}")
        if self.ref_v_max > self.v_max:
            raise ValueError(
                f"ref_v_max ({self.ref_v_max}) must not exceed v_max ({self.v_max}): the robot "
                "could never catch its reference"
            )

    @classmethod
    def printed(cls, **changes: Any) -> ControllerParams:
        """The law as printed in the paper, with only the errata's corrections.

        Linear springs with the cut-off at 1.5 d_des, the additive phase 2 of eq. (31) with
        ``φ̇ = ω`` in the EFD parameter, the unicycle tracking the raw particle, no
        reference governor and no separation monitor. The regularisation of eq. (25), the
        saturation and the Samson e2 term stay (errata). Used to measure what the printed
        law achieves.
        """
        base = cls(
            spring_model="linear",
            phase2_coupling="additive",
            sensing_factor=1.5,
            governor=False,
            safety_distance=0.0,
            phase2_clock="parameter",
            track_reference="raw",
        )
        return replace(base, **changes)

    def replace(self, **changes: Any) -> ControllerParams:
        """Return a copy with some fields changed (validated again)."""
        return replace(self, **changes)


def desired_spacing(params: ControllerParams, perimeter: float | None, n_robots: int) -> float:
    """The spring length actually used: ``d_des`` or an even share of the perimeter.

    Args:
        params: the controller parameters.
        perimeter: the curve's length (needed only for ``spacing="even"``).
        n_robots: robots per swarm, N ≥ 1.

    Returns:
        ``params.d_des`` for ``"fixed"``; ``perimeter / N`` for ``"even"``.

    Raises:
        ValueError: if N < 1, or the perimeter is missing/non-positive for ``"even"``.
    """
    if int(n_robots) != n_robots or n_robots < 1:
        raise ValueError(f"n_robots must be an integer >= 1, got {n_robots!r}")
    if params.spacing == "fixed":
        return float(params.d_des)
    if perimeter is None or not math.isfinite(float(perimeter)) or float(perimeter) <= 0:
        raise ValueError(f"spacing='even' needs a positive finite perimeter, got {perimeter!r}")
    return float(perimeter) / int(n_robots)
