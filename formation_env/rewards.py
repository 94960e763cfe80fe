"""The per-robot reward terms: their names, what they mean, and how the envs report them.

The five per-robot terms below are computed, compiled, by
:func:`formation_env.core.robot.reward_terms` on both step paths (the tests check it
against a plain-numpy oracle); ``spacing``, which needs the whole swarm's order along the
curve, is :func:`spacing_term` here. Every term is ≤ 0 and bounded, so a weighted sum
stays well scaled for any weights. The environments compute all terms every step and
report them unweighted: the PettingZoo env as flat numbers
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
``spacing`` (tasks with a spacing only)
    ``−|g − g*|``: the arc-length error of the robot's link to the next robot along the
    curve (:func:`formation_env.task.spacing.gap_error`; 0 for the chain's head), the
    same error that the success criterion bounds. At most the perimeter.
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
    "term_names",
]

#: the reward terms in reporting order; the keys of ``RewardWeights.as_dict()``
TERM_NAMES: tuple[str, ...] = ("distance", "spring", "collision", "effort", "tracking")
#: the term added on a task with a spacing
SPACING_TERM = "spacing"


def term_names(config: Any) -> tuple[str, ...]:
    """The reward terms of a task: :data:`TERM_NAMES`, plus ``spacing`` with a spacing."""
    return TERM_NAMES + ((SPACING_TERM,) if config.spacing is not None else ())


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
    names = TERM_NAMES + ((SPACING_TERM,) if info_key(SPACING_TERM) in info else ())
    return {k: float(info[info_key(k)]) for k in names}  # type: ignore[arg-type]


def spacing_term(gap_error: ArrayLike) -> NDArray[np.float64]:
    """Minus the link error along the curve, ``(B, N)``."""
    return 0.0 - np.asarray(gap_error, dtype=np.float64)
