"""Does the policy in the env reproduce the direct simulation of the paper's scenarios?

:mod:`formation_env.baselines.paper` simulates the controller directly (positions in,
commands out, float64 throughout). :class:`~formation_env.baselines.analytic.AnalyticPolicy`
runs the same controller through the env: it reconstructs its inputs from the float32
observations and its commands are normalised, clipped and integrated by the env. For each
of the six scenarios (:data:`formation_env.baselines.paper.SCENARIOS`) both are started
from the same state and the final distances to the curve are compared, together with the
paper module's own acceptance metrics (:func:`formation_env.baselines.paper.scenario_metrics`)
computed on both trajectories.

The env places the robots at the scenario's start positions (``spawn_positions``). The
paper's unicycles also have one random heading each; the env takes per-robot headings
when its ``spawn_heading`` accepts a sequence, and otherwise draws them itself — the
direct simulation is then started from the env's initial poses, so both runs still begin
in the same state (``headings`` in the record says which).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from formation_env import metrics
from formation_env.baselines.analytic import AnalyticPolicy
from formation_env.baselines.evaluate import _rollout_env
from formation_env.baselines.paper import (
    RUN_TIME,
    SCENARIOS,
    Scenario,
    SimResult,
    initial_state,
    scenario_metrics,
    simulate,
)
from formation_env.baselines.tasks import make_env
from formation_env.dynamics import DEFAULT_DT

__all__ = ["compare_with_direct", "reproduction_markdown", "REL_TOLERANCE", "ABS_FLOOR"]

#: the acceptance: final distances agree within 10 %
REL_TOLERANCE: float = 0.10
#: below this (units of length) two distances count as equal: the observations are
#: float32, whose resolution at the arena's scale (|x| ≤ 4) is 2.4e-7; a robot that the
#: direct simulation puts exactly on the curve (1e-16) is 1e-9 from it through the env
ABS_FLOOR: float = 1e-6


class _NoBar:
    def update(self, n: int) -> None:
        """Progress is reported per scenario, not per episode."""


def _scenario_env_kwargs(sc: Scenario, init: np.ndarray, max_cycles: int) -> tuple[dict, str]:
    """Env kwargs that start the scenario; ``headings`` is ``"scenario"`` or ``"env"``."""
    kwargs: dict[str, Any] = {
        "shape": sc.shape,
        "n_robots": sc.n_robots,
        "dynamics": sc.dynamics,
        "max_cycles": max_cycles,
        "spawn_positions": tuple((float(x), float(y)) for x, y in init[0, :, :2]),
    }
    if sc.dynamics != "unicycle":
        return kwargs, "scenario"
    try:  # per-robot headings, once the env's SpawnRegion accepts them
        make_env({**kwargs, "spawn_heading": tuple(float(h) for h in init[0, :, 2])})
        kwargs["spawn_heading"] = tuple(float(h) for h in init[0, :, 2])
        return kwargs, "scenario"
    except (ValueError, TypeError):
        return kwargs, "env"


def _rel(a: float, b: float) -> float:
    scale = max(abs(a), abs(b))
    return 0.0 if scale == 0.0 else abs(a - b) / scale


def _agree(a: float, b: float) -> bool:
    """Within :data:`REL_TOLERANCE`, or both below the observations' resolution."""
    return abs(a - b) <= REL_TOLERANCE * max(abs(a), abs(b)) + ABS_FLOOR


def _applied_commands(actions: np.ndarray, config: Any) -> np.ndarray:
    """The physical commands the env applied for normalised actions ``(..., 2)``."""
    from formation_env.dynamics import saturate_speed

    u = actions * config.action_scale
    return u if config.dynamics == "unicycle" else saturate_speed(u, config.limits.v_max)


def compare_with_direct(
    scenarios: Sequence[Scenario] = SCENARIOS,
    mode: str = "paper",
    t_end: float = RUN_TIME,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Run every scenario through the env and directly; one record per scenario.

    Args:
        scenarios: the scenarios (default: the paper's six).
        mode: the AnalyticPolicy mode (``"paper"`` or ``"robust"``).
        t_end: simulated seconds.
        progress: a tqdm bar over the scenarios.

    Returns:
        Records with the final mean / max distance of both runs and their relative
        difference, the paper module's acceptance metrics for both (``env_*`` /
        ``direct_*``: ``max_final_distance`` over t ≥ 20 s, ``settle_time``,
        ``chain_spring_error``, ``min_pair_distance``, ``passed``) and ``within_tolerance``.
    """
    from formation_env._progress import progress_bar

    out = []
    for sc in progress_bar(scenarios, desc="env vs direct", unit="scenario", enabled=progress):
        init = initial_state(sc, np.random.default_rng(sc.seed))  # (1, N, 2|3), as paper.py
        steps = int(round(t_end / DEFAULT_DT))
        kwargs, headings = _scenario_env_kwargs(sc, init, steps)

        env = make_env(kwargs)
        config = env.config
        policy = AnalyticPolicy(env, mode)
        roll = _rollout_env(policy, env, [sc.seed], _NoBar())
        params = policy.params
        shape = roll.shapes[0]
        start = roll.poses[0, 0]  # (N, 3) the env's initial state
        x0 = start[None] if sc.dynamics == "unicycle" else start[None, :, :2]
        direct = simulate(shape, params, x0, t_end, config.dt)
        env_res = SimResult(
            times=roll.times,
            poses=roll.poses.swapaxes(0, 1),  # (T+1, 1, N, 3)
            commands=_applied_commands(roll.actions, config).swapaxes(0, 1),  # (T, 1, N, 2)
            in_phase2=np.zeros((len(roll.times), 1, sc.n_robots), dtype=bool),
            fallback=np.zeros((len(roll.times), 1, sc.n_robots), dtype=bool),
            dynamics=sc.dynamics,
            d_des=direct.d_des,
            refs=np.zeros((len(roll.times), 1, sc.n_robots, 2)),
        )
        m_env = scenario_metrics(env_res, shape, params, sc.curve_tol, sc.spring_tol)
        m_dir = scenario_metrics(direct, shape, params, sc.curve_tol, sc.spring_tol)
        d_env = metrics.distance_to_curve(shape, roll.poses[0, -1, :, :2])  # (N,)
        d_dir = metrics.distance_to_curve(shape, direct.positions[-1, 0])
        rec: dict[str, Any] = {
            "scenario": sc.number,
            "name": sc.name,
            "mode": mode,
            "headings": headings,
            "env_final_mean_distance": float(d_env.mean()),
            "direct_final_mean_distance": float(d_dir.mean()),
            "env_final_max_distance": float(d_env.max()),
            "direct_final_max_distance": float(d_dir.max()),
            "max_position_gap": float(
                np.max(np.linalg.norm(roll.poses[0, -1, :, :2] - direct.positions[-1, 0], axis=-1))
            ),
        }
        rec["rel_diff_mean"] = _rel(
            rec["env_final_mean_distance"], rec["direct_final_mean_distance"]
        )
        rec["rel_diff_max"] = _rel(rec["env_final_max_distance"], rec["direct_final_max_distance"])
        rec["within_tolerance"] = _agree(
            rec["env_final_mean_distance"], rec["direct_final_mean_distance"]
        ) and _agree(rec["env_final_max_distance"], rec["direct_final_max_distance"])
        for key in (
            "max_final_distance",
            "settle_time",
            "chain_spring_error",
            "min_pair_distance",
            "passed",
        ):
            rec[f"env_{key}"] = m_env[key]
            rec[f"direct_{key}"] = m_dir[key]
        out.append(rec)
    return out


def reproduction_markdown(records: Sequence[dict[str, Any]]) -> str:
    """The comparison as a markdown table."""

    def f(v: Any) -> str:
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "—"
        return f"{v:.2e}" if isinstance(v, float) and abs(v) < 1e-2 and v != 0 else f"{v:.4f}"

    head = (
        "| # | scenario | final mean dist: env / direct | final max dist: env / direct | "
        "rel. diff (mean, max) | agree | max position gap | paper acceptance: env / direct |\n"
        "| --- | --- | --- | --- | --- | --- | --- | --- |\n"
    )

    def rel(r: dict[str, Any]) -> str:
        tiny = max(r["env_final_max_distance"], r["direct_final_max_distance"]) < ABS_FLOOR
        if tiny:
            return f"both < {ABS_FLOOR:g}"
        return f"{100 * r['rel_diff_mean']:.2f} %, {100 * r['rel_diff_max']:.2f} %"

    rows = [
        f"| {r['scenario']} | {r['name']} | {f(r['env_final_mean_distance'])} / "
        f"{f(r['direct_final_mean_distance'])} | {f(r['env_final_max_distance'])} / "
        f"{f(r['direct_final_max_distance'])} | {rel(r)} | "
        f"{'yes' if r['within_tolerance'] else 'NO'} | "
        f"{f(r['max_position_gap'])} | "
        f"{'pass' if r['env_passed'] else 'fail'} / {'pass' if r['direct_passed'] else 'fail'} |"
        for r in records
    ]
    return head + "\n".join(rows) + "\n"
