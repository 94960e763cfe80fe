"""The numpy reference path of the core: the test oracle of the fused step.

``ReferenceCore`` is a :class:`~formation_env.core.FormationCore` that resets and steps
with the straightforward array functions instead of the fused kernel: the dynamics of
:mod:`formation_env.dynamics`, the neighbours of :mod:`formation_env.neighbors`, each
target's geometry from the ``Shape`` (or ``FramedShape``) methods, then the compiled
latch and the observation and reward assembly of :mod:`formation_env.core.assembly`. The
schedule, the safety filter and the formation pass are the core's own. The equivalence
tests (``test_performance_equivalence.py``, ``test_one_step_path.py``, ...) hold the two
equal to 1e-9.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env import rewards
from formation_env.config import TaskConfig
from formation_env.core.assembly import (
    AssemblyConstants,
    AssemblyInputs,
    AssemblyOutputs,
    advance_phases,
    assemble,
)
from formation_env.core.sim import FormationCore, StepResult
from formation_env.dynamics import point_step, saturate_speed, unicycle_step
from formation_env.neighbors import two_nearest

__all__ = ["ReferenceCore", "make_core", "reduced_means"]


class ReferenceCore(FormationCore):
    """The core on the numpy reference path (see the module doc)."""

    STEP_PATH = "reference"

    def _assign_slots(self, rows: Any) -> None:
        """No shape bank: every target's geometry comes from its ``Shape``."""

    def _reset_rows(self, idx: NDArray[np.int64]) -> None:
        cfg = self.config
        self._geometry()
        newly = np.zeros((self.B, self.N), dtype=bool)
        newly[idx] = self.curve_dist[idx] <= cfg.curve_tolerance
        self._latch(newly)
        self._targets()
        self._assemble()

    def _advance(self, action: NDArray[np.float64]) -> StepResult:
        cfg = self.config
        a = np.clip(action, -1.0, 1.0)  # (B, N, 2)
        u = a * self._scale
        if self._unicycle:
            self.pose = unicycle_step(self.pose, u, cfg.dt, cfg.limits.v_max, cfg.limits.w_max)
            self.control = a
        else:
            v = saturate_speed(u, cfg.limits.v_max)
            pos = point_step(self.pose[..., :2], v, cfg.dt, None)
            self.pose = np.concatenate([pos, np.zeros((self.B, self.N, 1))], axis=-1)
            self.control = v / cfg.limits.v_max
        lim = cfg.arena_half_size
        np.clip(self.pose[..., :2], -lim, lim, out=self.pose[..., :2])
        self._last_action = a
        self.t += 1
        self._geometry()
        self.phase, self.latched = advance_phases(
            self.latched, self.phase, self.curve_dist, self.theta_c,
            float(cfg.tracking_rate * cfg.dt), float(cfg.curve_tolerance),
        )  # fmt: skip
        self._targets()
        self._assemble()
        self._formation_pass(None)
        return StepResult(self.obs, self.reward, self.terms, self.t >= cfg.max_cycles)

    def _per_target(self, fn_name: str, arg: NDArray[np.float64]) -> Any:
        """:meth:`_per_shape` for a schedule: the method of each swarm's present target in
        its frame (world units), once per group of swarms with the same target shape (a
        schedule has a few shapes, so this is a short loop, not one over swarms)."""
        k = self.shape_index
        groups = np.unique(k)
        if groups.size == 1:
            return getattr(self._framed(self._plan[groups[0]], slice(None)), fn_name)(arg)
        out: Any = None
        for g in groups.tolist():
            rows = np.nonzero(k == g)[0]
            res = getattr(self._framed(self._plan[g], rows), fn_name)(arg[rows])
            parts = res if isinstance(res, tuple) else (res,)
            if out is None:
                out = tuple(np.empty((self.B,) + np.shape(r)[1:]) for r in parts)
            for o, r in zip(out, parts):
                o[rows] = r
        return out if isinstance(res, tuple) else out[0]

    def _per_shape(self, fn_name: str, arg: NDArray[np.float64]) -> Any:
        """Call a Shape method on ``arg (B, N, ...)``: once for a shared shape, else once per
        swarm (a ``shape_sampler`` gives each swarm its own polynomial; a padded
        multi-shape kernel would remove this loop over swarms)."""
        if self._dynamic:
            return self._per_target(fn_name, arg)
        first = self.shapes[0]
        if all(s is first for s in self.shapes):
            return getattr(first, fn_name)(arg)
        outs = [getattr(s, fn_name)(arg[b : b + 1]) for b, s in enumerate(self.shapes)]
        if isinstance(outs[0], tuple):
            return tuple(np.concatenate(parts, axis=0) for parts in zip(*outs))
        return np.concatenate(outs, axis=0)

    def _geometry(self) -> None:
        self._arc_cache = None
        self._se_cache = None
        self._in_formation_cache = None
        self._means_cache = None
        pos = np.ascontiguousarray(self.pose[..., :2])  # (B, N, 2)
        self.F, self.G = self._per_shape("ip_and_gradient", pos)
        self.theta_c, self.curve_dist = self._per_shape("closest", pos)
        self.curve_point = self._per_shape("efd", self.theta_c)
        self.tangent = self._per_shape("efd_derivative", self.theta_c)
        self.nb = two_nearest(pos, self.config.sensing_radius)
        self._arc_cache = self._per_shape("arc_length", self.theta_c)

    def _latch(self, newly: NDArray[np.bool_]) -> None:
        self.phase = np.where(newly, self.theta_c, self.phase)
        self.latched = self.latched | newly

    def _targets(self) -> None:
        if self.latched.any():
            tgt = self._per_shape("efd", self.phase)
            self.target = np.where(self.latched[..., None], tgt, self.curve_point)
        else:
            self.target = self.curve_point

    def _assemble(self) -> None:
        """Observations, reward terms and rewards from the cache (compiled, with the
        per-robot formulas of :mod:`formation_env.core.robot`)."""
        B, N = self.B, self.N
        nb = self.nb
        out = AssemblyOutputs(
            obs=np.empty((B, N, self.obs_dim), dtype=np.float32),
            terms=np.empty((len(rewards.TERM_NAMES), B, N)),
            reward=np.empty((B, N)),
        )
        inputs = AssemblyInputs(
            pose=self.pose, control=self.control, action=self._last_action,
            center=self._center, shape_size=self._shape_size, F=self.F, G=self.G,
            curve_point=self.curve_point, tangent=self.tangent, curve_distance=self.curve_dist,
            nb_rel=nb.rel, nb_dist=nb.dist, nb_mask=nb.mask, target=self.target,
            latched=self.latched,
        )  # fmt: skip
        assemble(inputs, self._assembly_constants(), out)
        self.obs = out.obs
        self.terms = dict(zip(rewards.TERM_NAMES, out.terms))
        self.reward = self._base_reward = out.reward

    def _assembly_constants(self) -> AssemblyConstants:
        cfg = self.config
        return AssemblyConstants(
            exists=self._exists, d_des=float(cfg.d_des),
            spring_saturation=float(cfg.spring_saturation), radius=float(cfg.limits.radius),
            weights=self._weight_array, low=self.obs_low, high=self.obs_high,
        )  # fmt: skip


def make_core(config: TaskConfig, num_swarms: int = 1, fast: bool = True) -> FormationCore:
    """The core (``fast``) or its numpy oracle."""
    return FormationCore(config, num_swarms) if fast else ReferenceCore(config, num_swarms)


def reduced_means(core: FormationCore) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The swarm means of ``core``'s present arrays by the standalone reduction (what the
    core's own means, from the kernel and the formation pass, must equal bit for bit)."""
    from formation_env.core.reductions import swarm_means

    return swarm_means(
        core.curve_dist, core.spring_error(), core.in_formation(),
        tuple(core.terms[k] for k in rewards.TERM_NAMES), core.reward,
    )  # fmt: skip
