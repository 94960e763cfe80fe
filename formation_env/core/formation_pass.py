"""The swarm-level part of a step on a task with a spacing, compiled in one pass.

Why: after the per-robot kernel, a task with a spacing orders each swarm's robots along
the curve (the ring), takes every link's error, writes the four ring fields of the
observation, adds the two spacing reward terms and counts the success criterion's
sample. As numpy calls that was about twenty array operations per step, 40 % of a
PettingZoo step of ``Star6-v1``; here it is one compiled pass over the swarms, with the
per-swarm formulas of :mod:`formation_env.task.ring_order`,
:mod:`formation_env.task.success_count` and :mod:`formation_env.core.robot` compiled in
from where they are written once (the array functions of :mod:`formation_env.task.spacing`,
:mod:`formation_env.task.success` and :mod:`formation_env.rewards` run them too).

Shapes: B swarms, N robots, D observation columns.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from formation_env._jit import njit_variant
from formation_env._parallel_guard import parallel_section
from formation_env.core.robot import spacing_terms_of
from formation_env.task.ring_order import ring_of_swarm
from formation_env.task.success_count import count_swarm

__all__ = [
    "PARALLEL_MIN_ROBOTS",
    "PassInputs",
    "PassOutputs",
    "PassParams",
    "formation_pass",
    "new_pass_outputs",
]

#: from this many robots in all the pass runs threaded (the fused step's threshold)
PARALLEL_MIN_ROBOTS: int = 2048


class PassInputs(NamedTuple):
    """What the pass reads, all C-contiguous.

    Attributes:
        arc: ``(B, N)`` arc position of each robot's projection on the curve.
        curve_dist: ``(B, N)`` each robot's distance to the curve.
        nearest: ``(B, N)`` each robot's nearest-neighbour distance.
        base_reward: ``(B, N)`` the reward of the per-robot terms.
        perimeter, desired_gap, gap_limit: ``(B,)`` each swarm's curve length, desired
            gap and absolute link tolerance.
        counted: ``(B,)`` bool, the swarms whose success sample this pass counts (a reset
            counts only the swarms it resets).
    """

    arc: NDArray[np.float64]
    curve_dist: NDArray[np.float64]
    nearest: NDArray[np.float64]
    base_reward: NDArray[np.float64]
    perimeter: NDArray[np.float64]
    desired_gap: NDArray[np.float64]
    gap_limit: NDArray[np.float64]
    counted: NDArray[np.bool_]


class PassParams(NamedTuple):
    """The task's constants of the pass.

    Attributes:
        head_breaks: the head's gap is no link (fixed spacing, or a single robot).
        curve_tolerance: the success criterion's.
        w_spacing, w_precision: the weights of the two spacing terms.
        obs_column: the first of the four ring columns of the observation.
        obs_low, obs_high: ``(4,)`` float32, their bounds.
        in_formation_column, reward_column: the columns of the swarm means
            (:data:`~formation_env.core.reductions.SWARM_MEAN_COLUMNS`) the pass changes.
    """

    head_breaks: bool
    curve_tolerance: float
    w_spacing: float
    w_precision: float
    obs_column: int
    obs_low: NDArray[np.float32]
    obs_high: NDArray[np.float32]
    in_formation_column: int
    reward_column: int


class PassOutputs(NamedTuple):
    """What the pass writes; ``(B, N)`` unless stated.

    Attributes:
        order, ahead, behind, head, tail: the ring (:class:`~formation_env.task.spacing.Ring`).
        gap_error: each robot's link error; spacing_error: ``(B,)`` its mean over the
            swarm (the infos' ``spacing_error``); spacing, precision: the two reward terms.
        reward: the reward with the spacing terms (the base reward where both weights are 0).
        formed: each robot's share of the criterion's test (on the curve, its link within
            tolerance).
        obs: ``(B, N, D)`` float32, the observation (its ring columns written here).
        formed_run: ``(B,)`` int64 and min_pair ``(B,)``: the criterion's counters,
            updated in place for the counted swarms.
        means: ``(B, K + 4)`` and all_in ``(B,)``: the swarm means of the step
            (:func:`~formation_env.core.reductions.swarm_means`), their in-formation and
            reward columns and ``all_in`` updated in place, by the same sums in robot
            order.
    """

    order: NDArray[np.int64]
    ahead: NDArray[np.float64]
    behind: NDArray[np.float64]
    head: NDArray[np.bool_]
    tail: NDArray[np.bool_]
    gap_error: NDArray[np.float64]
    spacing_error: NDArray[np.float64]
    spacing: NDArray[np.float64]
    precision: NDArray[np.float64]
    reward: NDArray[np.float64]
    formed: NDArray[np.bool_]
    obs: NDArray[np.float32]
    formed_run: NDArray[np.int64]
    min_pair: NDArray[np.float64]
    means: NDArray[np.float64]
    all_in: NDArray[np.bool_]


def new_pass_outputs(
    obs: NDArray[np.float32],
    formed_run: NDArray[np.int64],
    min_pair: NDArray[np.float64],
    means: tuple[NDArray[np.float64], NDArray[np.bool_]],
) -> PassOutputs:
    """Fresh ``(B, N)`` outputs around the core's ``obs``, counters and swarm means."""
    B, N = obs.shape[:2]
    return PassOutputs(
        order=np.empty((B, N), dtype=np.int64), ahead=np.empty((B, N)),
        behind=np.empty((B, N)), head=np.zeros((B, N), dtype=np.bool_),
        tail=np.zeros((B, N), dtype=np.bool_), gap_error=np.empty((B, N)),
        spacing_error=np.empty(B), spacing=np.empty((B, N)), precision=np.empty((B, N)),
        reward=np.empty((B, N)),
        formed=np.empty((B, N), dtype=np.bool_), obs=obs, formed_run=formed_run,
        min_pair=min_pair, means=means[0], all_in=means[1],
    )  # fmt: skip


def _pass_body(inp_fields, params_fields, out_fields, nchunks):
    # swarms in nchunks contiguous ranges (prange: threads in the parallel variant, a
    # plain loop in the serial one, where nchunks is 1); each swarm reads and writes only
    # its own rows, so both variants give the same bits
    inp = PassInputs(*inp_fields)
    params = PassParams(*params_fields)
    out = PassOutputs(*out_fields)
    B = inp.arc.shape[0]
    per = (B + nchunks - 1) // nchunks
    for ch in numba.prange(nchunks):
        for b in range(ch * per, min(B, (ch + 1) * per)):
            _swarm(inp, params, out, b)


@numba.njit(cache=True)
def _swarm(inp, params, out, b):
    """The pass for swarm ``b``."""
    N = inp.arc.shape[1]
    weighted = params.w_spacing != 0.0 or params.w_precision != 0.0
    j = params.obs_column
    low = params.obs_low
    high = params.obs_high
    obs = out.obs
    ring_of_swarm(inp.arc, inp.perimeter, out.order, out.ahead, out.behind, out.head,
                  out.tail, b)  # fmt: skip
    want = inp.desired_gap[b]
    limit = inp.gap_limit[b]
    total = 0.0
    acc_i = 0.0
    acc_r = 0.0
    every = True
    for i in range(N):
        e = abs(out.ahead[b, i] - want)
        if (params.head_breaks or N == 1) and out.head[b, i]:
            e = 0.0
        out.gap_error[b, i] = e
        total += e
        term, bonus = spacing_terms_of(e, limit)
        out.spacing[b, i] = term
        out.precision[b, i] = bonus
        base = inp.base_reward[b, i]
        # left to right after the per-robot terms, as Σ_k w_k·term_k in term order
        out.reward[b, i] = (
            base + params.w_spacing * term + params.w_precision * bonus if weighted else base
        )
        formed = inp.curve_dist[b, i] <= params.curve_tolerance and e <= limit
        out.formed[b, i] = formed
        acc_i += 1.0 if formed else 0.0
        every = every and formed
        acc_r += out.reward[b, i]
        fields = (
            out.ahead[b, i] - want,
            out.behind[b, i] - want,
            1.0 if out.head[b, i] else 0.0,
            1.0 if out.tail[b, i] else 0.0,
        )
        for k in range(4):
            v = min(max(fields[k], np.float64(low[k])), np.float64(high[k]))
            obs[b, i, j + k] = np.float32(v)
    out.spacing_error[b] = total / N
    # reductions.swarm_range's sums, for the two columns that change here
    out.means[b, params.in_formation_column] = acc_i / N
    out.means[b, params.reward_column] = acc_r / N
    out.all_in[b] = every
    if inp.counted[b]:
        count_swarm(inp.curve_dist, inp.nearest, out.gap_error, inp.gap_limit,
                    params.curve_tolerance, out.formed_run, out.min_pair, b)  # fmt: skip


_pass_serial = njit_variant(_pass_body, parallel=False)
_pass_parallel = njit_variant(_pass_body, parallel=True)


def formation_pass(inputs: PassInputs, params: PassParams, outputs: PassOutputs) -> None:
    """Run the pass, threaded from :data:`PARALLEL_MIN_ROBOTS` robots (named tuples cross
    numba's dispatcher as plain tuples: typing a named tuple there costs microseconds per
    call)."""
    B, N = inputs.arc.shape
    nthreads = numba.get_num_threads()
    args = (tuple(inputs), tuple(params), tuple(outputs))
    if B * N >= PARALLEL_MIN_ROBOTS and nthreads > 1 and B > 1:
        with parallel_section():  # workqueue layer: one launch at a time
            _pass_parallel(*args, min(B, 4 * nthreads))
    else:
        _pass_serial(*args, 1)
