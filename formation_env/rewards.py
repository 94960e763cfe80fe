"""The per-robot reward terms: their names, what they mean, and how the envs report them.

The eight per-robot terms below are computed, compiled, by
:func:`formation_env.core.robot.reward_terms` on both step paths (the tests check it
against a plain-numpy oracle); ``spacing`` and ``spacing_precision``, which need the whole
swarm's order along the curve, are :func:`spacing_term` and :func:`spacing_precision_term`
here, computed by the env's formation pass. Every term is bounded (the penalties ≤ 0, the
two precision bonuses in (0, 1]), so a weighted sum stays well scaled for any weights. The
environments compute all terms every step and report them unweighted: the PettingZoo env
as flat numbers
``infos[agent]["reward_<term>"]`` (:data:`TERM_INFO_KEYS`; :func:`terms_from_info` gives
them back as a dict), the Gymnasium envs as the dict ``info["reward_terms"]``;
``reward = Σ_k weight_k · term_k`` (:class:`formation_env.config.RewardWeights`), so a
weight of 0 switches a term off.

Terms (units of length unless stated):

``distance``
    ``−s·log(1 + |F|/s)``, with F the normalised implicit polynomial (mean ‖∇F‖ = 1 on the
    curve, so F is a first-order signed distance there) and s the shape size. Near the
    curve it is the algebraic distance −|F| of eq. (19); far away it grows only
    logarithmically (a degree-d polynomial gives ≈ −s·d·log r), so the degree-14 star's
    F ≈ 1e7 at the arena's corners costs ≈ −28 instead of −1e7, and unlike a tanh the
    term never goes flat: its slope in |F| is 1/(1 + |F|/s) > 0 everywhere.
``spring``
    mean over the existing neighbour slots of ``min(|d − d_des|, R − d_des)``; eq. (18)'s
    spring error, saturated at the sensing radius R (see
    :func:`formation_env.metrics.spring_error_saturated`). 0 for a single robot.
``collision``
    ``−`` the number (0, 1, 2) of the two nearest neighbours closer than two radii.
``effort``
    ``−mean(a²)`` of the normalised action a ∈ [−1, 1]² (dimensionless; minus
    :func:`formation_env.metrics.action_effort`, which the evaluation reports).
``tracking``
    ``−‖p − p*‖`` to the phase-2 EFD target p* of eq. (26)–(27) once the robot has
    latched it, else the distance to the closest curve point (continuous at the latch).
``geometric``
    ``−δ``, minus the geometric (Euclidean) distance δ to the closest curve point. Why
    beside ``distance``: a degree-14 F is nearly flat and small deep inside the star, so
    the algebraic term barely penalises robots parked at its centre (a learner found that
    optimum); the geometric distance has slope 1 everywhere.
``precision``
    ``exp(−δ/ℓ)`` with ℓ = :data:`PRECISION_LENGTH` (0.01): a bonus that pays for the last
    millimetres to the curve, where ``−δ`` is nearly flat after reward normalisation.
``proximity``
    ``−Σ_j max(0, 1 − d_j/m)`` over the two sensed nearest neighbours j, margin m =
    :data:`PROXIMITY_MARGIN` (0.06, twice the success criterion's closest allowed pair):
    a penalty that grows linearly from 0 at m, so it warns before the contacts that
    ``collision`` counts (below two radii, 0.05) and before the approach closer than 0.03
    that fails an episode. Over the two nearest only, so it is local and O(N); it equals
    the sum over all robots unless a third robot is within m as well.
``spacing`` (tasks with a spacing only)
    ``−|g − g*|``: the arc-length error of the robot's link to the next robot along the
    curve (:func:`formation_env.task.spacing.gap_error`; 0 for the chain's head), the
    same error that the success criterion bounds. At most the perimeter.
``spacing_precision`` (tasks with a spacing only)
    ``exp(−|g − g*|/(τ/2))`` with τ the success criterion's tolerance of that link
    (:meth:`formation_env.task.success.SuccessCriterion.gap_limit`): ``spacing`` is as
    flat at τ/10 as at 10τ, and this bonus pays for the last part of the tolerance, as
    ``precision`` does for the curve.

The v2 tasks (:mod:`formation_env.task.registry`) reward ``geometric``, ``precision``,
``spacing``, ``spacing_precision``, ``collision`` (weight 3) and ``proximity`` (3): the
reward PPO learns the formation from. The v1 tasks keep ``distance`` and ``spacing``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "TERM_NAMES",
    "TERM_INFO_KEYS",
    "info_key",
    "terms_from_info",
    "spacing_term",
    "spacing_precision_term",
    "term_names",
    "SPACING_TERM",
    "SPACING_TERMS",
    "PRECISION_LENGTH",
    "PROXIMITY_MARGIN",
    "SPACING_PRECISION_FRACTION",
]

#: the reward terms in reporting order; the keys of ``RewardWeights.as_dict()``
TERM_NAMES: tuple[str, ...] = (
    "distance",
    "spring",
    "collision",
    "effort",
    "tracking",
    "geometric",
    "precision",
    "proximity",
)
#: the link-error term added on a task with a spacing
SPACING_TERM = "spacing"
#: the terms added on a task with a spacing, in reporting order
SPACING_TERMS: tuple[str, ...] = (SPACING_TERM, "spacing_precision")
#: length scale ℓ of the ``precision`` bonus exp(−δ/ℓ)
PRECISION_LENGTH = 0.01
#: margin m of the ``proximity`` penalty (twice the success criterion's closest pair, 0.03)
PROXIMITY_MARGIN = 0.06
#: the ``spacing_precision`` bonus decays over this fraction of the link tolerance τ
SPACING_PRECISION_FRACTION = 0.5


def term_names(config: Any) -> tuple[str, ...]:
    """The reward terms of a task: :data:`TERM_NAMES`, plus :data:`SPACING_TERMS` with a
    spacing."""
    return TERM_NAMES + (SPACING_TERMS if config.spacing is not None else ())


def info_key(term: str) -> str:
    """The flat info key of a reward term: ``"reward_" + term``.

    Flat numeric infos (no nested dicts) are what multi-agent libraries that turn infos into
    tensors (TorchRL's ``PettingZooWrapper``, BenchMARL) can read.
    """
    return f"reward_{term}"


#: the flat info keys of :data:`TERM_NAMES`, in the same order
TERM_INFO_KEYS: tuple[str, ...] = tuple(info_key(k) for k in TERM_NAMES)


def terms_from_info(info: Mapping[str, object]) -> dict[str, float]:
    """The unweighted reward terms of one agent's flat info, keyed by term name (the
    spacing term too, on a task with a spacing)."""
    names = TERM_NAMES + (SPACING_TERMS if info_key(SPACING_TERM) in info else ())
    return {k: float(info[info_key(k)]) for k in names}  # type: ignore[arg-type]


def _spacing_terms(gap_error: ArrayLike, gap_limit: ArrayLike) -> tuple[NDArray, NDArray]:
    e = np.ascontiguousarray(gap_error, dtype=np.float64)
    tau = np.ascontiguousarray(np.broadcast_to(np.asarray(gap_limit, dtype=np.float64),
                                               e.shape[:1]))  # fmt: skip
    term, bonus = np.empty(e.shape), np.empty(e.shape)
    from formation_env.core.robot import spacing_rows  # compiled: imports numba

    spacing_rows(e, tau, term, bonus)
    return term, bonus


def spacing_term(gap_error: ArrayLike) -> NDArray[np.float64]:
    """Minus the link error along the curve, ``(B, N)``."""
    e = np.asarray(gap_error, dtype=np.float64)
    return _spacing_terms(e, np.ones(e.shape[0]))[0]


def spacing_precision_term(gap_error: ArrayLike, gap_limit: ArrayLike) -> NDArray[np.float64]:
    """``exp(−e/(τ/2))`` of the link error ``e (B, N)``, τ = the success criterion's link
    tolerance per swarm ``(B,)`` (:meth:`~formation_env.task.success.SuccessCriterion.
    gap_limit`)."""
    return _spacing_terms(gap_error, gap_limit)[1]
