"""Reference policies and the evaluation harness.

* :class:`AnalyticPolicy` — the paper's controller (:mod:`formation_env.control`) acting
  through the env's observations (``mode="paper"`` or ``"robust"``).
* :class:`RandomPolicy`, :class:`ZeroPolicy` — floors.
* :class:`Policy` — the protocol every evaluated policy satisfies (PPO checkpoints too);
  :class:`BatchPolicy` — the optional batched form.
* :func:`evaluate`, :func:`compare` — every policy on the same seeds, with the metrics of
  :mod:`formation_env.baselines.evaluate` and 95 % confidence intervals.
* :data:`TASKS` — named tasks (``ellipse5``, ``star6``, ``single``, ``*_point``).
"""

from __future__ import annotations

from formation_env.baselines.analytic import (
    AnalyticPolicy,
    controller_params_for,
    decode_observations,
)
from formation_env.baselines.evaluate import (
    METRICS,
    SUCCESS_DISTANCE,
    SUCCESS_MIN_PAIR,
    EvaluationResult,
    compare,
    evaluate,
)
from formation_env.baselines.policies import (
    ArrayPolicy,
    BatchPolicy,
    Policy,
    RandomPolicy,
    ZeroPolicy,
)
from formation_env.baselines.specs import POLICY_NAMES, load_policy_spec
from formation_env.baselines.tasks import TASKS, Task, get_task, list_tasks, make_env, resolve_task

__all__ = [
    "AnalyticPolicy",
    "RandomPolicy",
    "ZeroPolicy",
    "Policy",
    "BatchPolicy",
    "ArrayPolicy",
    "POLICY_NAMES",
    "load_policy_spec",
    "controller_params_for",
    "decode_observations",
    "evaluate",
    "compare",
    "EvaluationResult",
    "METRICS",
    "SUCCESS_DISTANCE",
    "SUCCESS_MIN_PAIR",
    "TASKS",
    "Task",
    "get_task",
    "list_tasks",
    "make_env",
    "resolve_task",
]
