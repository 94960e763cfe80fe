"""The paper's controller as a policy: observations in, normalised actions out.

:class:`AnalyticPolicy` wraps :func:`formation_env.control.controller_step` — it never
re-implements the law. Every step it

1. stacks the per-agent observations into ``(B, N, obs_dim)`` (B = 1 in a ParallelEnv);
2. decodes what the controller needs (:func:`decode_observations`): the robot's pose in
   the world frame (shape-frame position + ``shape.center``, heading from cos/sin), its
   two nearest neighbours' relative positions rotated back from the robot frame to the
   world frame, and the sensing mask;
3. calls the batched controller once for all robots (no Python loop over robots);
4. divides the command by the env's actuator limits (``config.action_scale``) to get
   actions in [−1, 1].

Its internal state is the controller's :class:`~formation_env.control.ControllerState`:
the virtual point particle of each unicycle (section 4.4), the low-pass filter and its
backward differences (eq. (10)-(11)), the phase flags, each robot's curve parameter θ_i
and the robust-mode latches. It is created from the first observation of an episode and
cleared by ``reset``.

The policy uses only the observations and the public task spec: ``env.shape`` (the
curve's IP and EFD, which the paper's robots are given) and ``env.config`` (control
period, limits, d_des, sensing radius).

On a dynamic task (a ``TaskConfig.schedule`` that switches or moves the target,
:mod:`formation_env.task.schedule`) the policy reads the schedule from the task spec and
takes the target at its own clock: it feeds the observed ``frame_velocity`` forward,
leads the target by the tracking filter's lag, and on a switch sends every robot back to
phase 1 towards the new curve (see ``docs/dynamic.md``).

The two modes differ only in the phase-1 law (``ControllerParams.phase1_law``); every
other parameter is the controller's default, including its documented additions to the
printed law (see :class:`~formation_env.control.ControllerParams`: the spring model, the
phase-2 coupling, the unicycles' reference governor). Those can be switched back through
keyword overrides, e.g. ``AnalyticPolicy(env, "paper", phase2_coupling="additive")``.

Where the env's task and the controller's defaults overlap, the controller is derived from
the env (:func:`controller_params_for`) so both sides agree: ``d_des`` = ``config.d_des``;
``v_max``/``w_max`` = the env's actuator limits (so a saturated command maps to ±1);
the virtual particle's speed limit and the feed-forward clamp ``u2r_max`` keep their
default ratios to those limits; the spring cut-off ``sensing_factor · d_des`` is shrunk to
the env's sensing radius if that is smaller (a spring the env cannot sense cannot act).
With the defaults (cut-off 0.15 < sensing radius 0.5) the env's mask never hides a spring
the controller would use, so the policy sees exactly the inputs of the direct simulation
in :mod:`formation_env.baselines.paper`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env.baselines.policies import ArrayPolicy
from formation_env.config import TaskConfig
from formation_env.control import (
    ControllerParams,
    ControllerState,
    RingInputs,
    controller_step,
    init_controller_state,
)
from formation_env.control.params import desired_spacing
from formation_env.core.layout import OBS_INDEX, obs_dim
from formation_env.task.schedule import FramedShape

__all__ = [
    "AnalyticPolicy",
    "MODES",
    "controller_params_for",
    "decode_frame_velocity",
    "decode_observations",
    "decode_ring",
]

#: ``paper``: eq. (25) regularised and saturated (errata fixed); ``robust``: the robust
#: phase-1 variant of :mod:`formation_env.control.formation`
MODES: tuple[str, ...] = ("paper", "robust")


def controller_params_for(
    config: TaskConfig,
    mode: str = "paper",
    base: ControllerParams | None = None,
    **overrides: Any,
) -> ControllerParams:
    """Controller parameters that agree with the env's task (see the module docstring).

    Args:
        config: the env's task.
        mode: ``"paper"`` or ``"robust"`` (the phase-1 law).
        base: parameters to start from (the paper defaults if ``None``).
        **overrides: ControllerParams fields set last, e.g. ``phase2_coupling="additive"``.

    Raises:
        ValueError: an unknown mode or override field.
    """
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; use one of {list(MODES)}")
    base = ControllerParams() if base is None else base
    valid = {f.name for f in dataclasses.fields(ControllerParams)}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ValueError(f"unknown ControllerParams field(s) {unknown}; valid: {sorted(valid)}")
    lim = config.limits
    factor = base.sensing_factor  # the spring cut-off is factor · d_des ...
    if factor * config.d_des > config.sensing_radius:  # ... and cannot exceed the sensor
        factor = config.sensing_radius / config.d_des
    ring = {}
    if config.spacing is not None:  # a formation task: spacing by the ring law
        ring = {"phase2_coupling": "ring", "ring_spacing": config.spacing,
                "point_separation": True}  # fmt: skip
    derived = base.replace(
        **ring,
        phase1_law=mode,
        d_des=config.d_des,
        v_max=lim.v_max,
        w_max=lim.w_max,
        ref_v_max=base.ref_v_max * lim.v_max / base.v_max,
        u2r_max=base.u2r_max * lim.w_max / base.w_max,
        sensing_factor=factor,
    )
    return derived.replace(**overrides) if overrides else derived


#: observation length of a task with a spacing (the ring fields follow the v0 fields)
_WITH_RING_DIM = OBS_INDEX["ring_tail"].stop
#: ... and of a task whose target frame moves (its velocity comes last)
_WITH_FRAME_DIM = OBS_INDEX["frame_velocity"].stop


def decode_observations(
    obs: NDArray[np.floating], center: NDArray[np.float64], dynamics: str
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """The controller's inputs from per-robot observations (layout: ``OBS_INDEX``).

    Args:
        obs: ``(B, N, obs_dim)`` observations.
        center: ``(2,)`` the shape's centre (the observation's position is relative to it).
        dynamics: ``"unicycle"`` or ``"point"``.

    Returns:
        ``own`` — ``(B, N, 3)`` world poses for unicycles, ``(B, N, 2)`` positions for points;
        ``rel`` — ``(B, N, 2, 2)`` neighbour minus own position in the world frame;
        ``mask`` — ``(B, N, 2)`` sensed neighbours.
    """
    o = np.asarray(obs, dtype=np.float64)
    if o.ndim != 3 or o.shape[-1] not in (obs_dim(), _WITH_RING_DIM, _WITH_FRAME_DIM):
        raise ValueError(
            f"observations must be (B, N, {obs_dim()}), (B, N, {_WITH_RING_DIM}) with the "
            f"ring fields or (B, N, {_WITH_FRAME_DIM}) with the frame's, got {o.shape}"
        )
    c = o[..., OBS_INDEX["cos_heading"].start]  # (B, N)
    s = o[..., OBS_INDEX["sin_heading"].start]
    pos = o[..., OBS_INDEX["position"]] + np.asarray(center, dtype=np.float64)  # (B, N, 2)
    nb = np.stack([o[..., OBS_INDEX["nb0_rel"]], o[..., OBS_INDEX["nb1_rel"]]], axis=2)
    cc, ss = c[..., None], s[..., None]  # (B, N, 1) broadcast over the two slots
    x, y = nb[..., 0], nb[..., 1]  # (B, N, 2) robot frame
    rel = np.stack([cc * x - ss * y, ss * x + cc * y], axis=-1)  # (B, N, 2, 2) world
    mask = o[..., OBS_INDEX["nb_mask"]] > 0.5  # (B, N, 2)
    if dynamics == "unicycle":
        own = np.concatenate([pos, np.arctan2(s, c)[..., None]], axis=-1)  # (B, N, 3)
    else:
        own = pos
    return own, rel, mask


def decode_ring(obs: NDArray[np.floating]) -> RingInputs:
    """The ring links from observations ``(B, N, obs_dim)`` of a task with a spacing."""
    o = np.asarray(obs, dtype=np.float64)
    return RingInputs(
        ahead_error=o[..., OBS_INDEX["ring_ahead_error"].start],
        behind_error=o[..., OBS_INDEX["ring_behind_error"].start],
        head=o[..., OBS_INDEX["ring_head"].start] > 0.5,
    )


def decode_frame_velocity(obs: NDArray[np.floating]) -> NDArray[np.float64]:
    """The moving frame's velocity at each robot's curve point, world frame, ``(B, N, 2)``,
    from observations of a task whose target moves (rotated back from the robot frame)."""
    o = np.asarray(obs, dtype=np.float64)
    c = o[..., OBS_INDEX["cos_heading"].start]
    s = o[..., OBS_INDEX["sin_heading"].start]
    v = o[..., OBS_INDEX["frame_velocity"]]
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


class AnalyticPolicy(ArrayPolicy):
    """The controller of Esin & Ünel (sections 3-4), acting through the env's observations.

    Args:
        env: the env it acts in (PettingZoo ParallelEnv, the centralised Gymnasium env or
            its native vector env); only ``env.shape`` and ``env.config`` are read.
        mode: ``"paper"`` — the law as printed, with its errata fixed (eq. (9), (15), (25)
            regularised); ``"robust"`` — the robust phase-1 variant.
        params: ControllerParams to derive from (paper defaults if ``None``).
        **overrides: ControllerParams fields set after the derivation.

    Raises:
        ValueError: an unknown mode or parameter, or an env that is not a formation env.
    """

    def __init__(
        self,
        env: Any,
        mode: str = "paper",
        params: ControllerParams | None = None,
        **overrides: Any,
    ) -> None:
        super().__init__(env)
        self.mode = mode
        self.params: ControllerParams = controller_params_for(
            self.config, mode, params, **overrides
        )
        self.dynamics: str = self.config.dynamics
        self.dt: float = self.config.dt
        self._scale = self.config.action_scale  # (2,)
        self._state: ControllerState | None = None
        self._shape: Any = None
        schedule = self.config.schedule
        #: a dynamic task's schedule and its shapes (the public task spec), else None
        self._schedule = None if schedule is None or schedule.is_static else schedule
        self._plan: tuple[Any, ...] = ()
        self._target_index = 0
        if self._schedule is not None:
            from formation_env.core.sim import resolve_shape

            self._plan = tuple(resolve_shape(s) for s in self._schedule.shapes)
        #: how far ahead of the present the target is taken: a unicycle tracks its
        #: particle through the low-pass filter, whose output lags a ramp by
        #: dt·η/(1 − η) (0.2 s by default); a particle that leads by as much puts the
        #: filtered reference, and so the robot, on the present curve of a moving target
        self._lead = 0.0
        if self.dynamics == "unicycle" and self.params.track_reference == "filtered":
            self._lead = self.dt * self.params.eta / (1.0 - self.params.eta)

    @property
    def state(self) -> ControllerState | None:
        """The controller state of the running episode (``None`` right after ``reset``)."""
        return self._state

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Forget the episode: the next observation re-initialises particles and filters.

        The controller is deterministic, so the seeds are not used.
        """
        self._state = None
        self._shape = None

    def _episode_shape(self) -> Any:
        if self._schedule is not None:
            return self._plan[0]
        env = self.env
        shapes = getattr(env, "shapes", None)
        if shapes is not None and not hasattr(env, "shape"):  # the vector env
            first = shapes[0]
            if any(s is not first for s in shapes):
                raise ValueError(
                    "AnalyticPolicy drives a vector env only when all sub-envs share one shape"
                )
            return first
        return env.shape

    def act_batch(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """``(B, N, obs_dim)`` observations -> ``(B, N, 2)`` actions in [−1, 1].

        The first call after ``reset`` fixes B and starts the controller at the observed
        poses (the virtual particles start at the robots, as in section 4.4).
        """
        obs = np.asarray(obs)
        if obs.ndim != 3 or obs.shape[1] != self.n_robots:
            raise ValueError(f"observations must be (B, {self.n_robots}, obs_dim), got {obs.shape}")
        if self._state is None:
            self._shape = self._episode_shape()
        own, rel, mask = decode_observations(obs, self._shape.center, self.dynamics)
        if self._state is None:
            self._state = init_controller_state(own, self.params, self._shape)
        elif self._state.batch_shape != obs.shape[:2]:
            raise ValueError(
                f"the episode started with {self._state.batch_shape[0]} swarm(s) but got "
                f"{obs.shape[0]}; call reset() first"
            )
        ring = decode_ring(obs) if self.config.spacing is not None else None
        shape, frame_velocity = self._shape, None
        if self._schedule is not None:
            shape = self._target_now()
            if self._schedule.moves:
                frame_velocity = decode_frame_velocity(obs)
        self._state, cmd = controller_step(
            shape, self.params, self._state, own, rel, mask, self.dt, self.dynamics,
            ring=ring, frame_velocity=frame_velocity,
        )  # fmt: skip  # cmd: (B, N, 2) physical units
        return np.clip(cmd / self._scale, -1.0, 1.0).astype(np.float32)

    def _target_now(self) -> FramedShape:
        """The schedule's target at the controller's time, in the world frame.

        On a switch every robot re-enters phase 1 towards the new curve (the spacing mode
        stays; the ring law spreads the robots again in the cyclic order they arrive in),
        and the spring length of even spacing follows the target's perimeter.
        """
        assert self._state is not None
        schedule = self._schedule
        tau = self._state.time + self._lead
        k = int(schedule.index_at(tau)[0])
        shape = FramedShape.at(self._plan[k], schedule.pose_at(tau))
        st = self._state
        if st.step == 0:
            self._target_index = k
        elif k != self._target_index:
            self._target_index = k
            st = dataclasses.replace(
                st,
                in_phase2=np.zeros_like(st.in_phase2),
                fallback=np.zeros_like(st.fallback),
                check_dist=np.full_like(st.check_dist, np.nan),
            )
        st = dataclasses.replace(
            st, d_des=desired_spacing(self.params, float(shape.perimeter), self.n_robots)
        )
        self._state = st
        return shape
