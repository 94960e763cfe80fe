"""Every policy with and without the barrier safety filter, and the study's deadlock cells.

Run: ``python -m benchmarks.safety_policies`` (``--quick``: 4 episodes a cell; ``--out
FILE``: the JSON, default ``docs/data/safety_policies.json``). It prints two markdown
tables (the ones in ``docs/safety.md``).

1. **Policies × tasks, filter off and on**: the reference, the paper's law, random actions
   and the shipped PPO checkpoint of Star6-v2, on Star6-v2 (N = 6, 24, 48), the chain
   Ellipse5Chain-v2 and the dynamic Moving-v2 and Switch-v2; the same seeds for both
   (20 a cell). Reported: success with its Wilson interval, time to formation, the
   closest pair of robots over the episodes (the worst, not the mean) and the share of
   robot-steps whose command the filter changed.
2. **The formation study's deadlock cells** (``docs/formation.md``): the reference on
   ``random_3`` and ``random_7`` with 24 unicycles, both spacings, 2400 steps, seeds
   0 … 49. With its own speed-and-separation monitor (the study's setting; one episode
   in each cell deadlocks) against the monitor off and the barrier filter on.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import numpy as np

from formation_env._atomic import atomic_path

__all__ = ["policy_rows", "deadlock_rows", "main"]

POLICIES: tuple[str, ...] = (
    "reference",
    "paper",
    "random",
    "ppo:training/checkpoints/star6_v2.zip",
)
TASKS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("Star6-v2", {}),
    ("Star6-v2 N=24", {"n_robots": 24}),
    ("Star6-v2 N=48", {"n_robots": 48}),
    ("Ellipse5Chain-v2", {}),
    ("Moving-v2", {}),
    ("Switch-v2", {}),
)


def _summary_row(res: Any) -> dict[str, Any]:
    s = res.summary
    closest = [e["min_pair_distance"] for e in res.episodes if e["min_pair_distance"] is not None]
    return {
        "success": s["success_rate"],
        "success_low": s["success_rate_ci_low"],
        "success_high": s["success_rate_ci_high"],
        "time_to_formation": s["time_to_formation"],
        "closest_pair": float(min(closest)) if closest else None,
        "filter_active": s.get("safety_intervention_rate"),
        "wall_s": res.wall_time,
    }


def policy_rows(episodes: int) -> list[dict[str, Any]]:
    """Section 1: one row per (task, policy, filter)."""
    from formation_env.baselines.evaluate import evaluate

    rows = []
    for label, changes in TASKS:
        task = label.split()[0]
        for policy in POLICIES:
            for safety in (None, "barrier"):
                kwargs = {"task": task, **changes, "safety_filter": safety}
                try:
                    res = evaluate(policy, kwargs, episodes=episodes)
                except ValueError as exc:  # a checkpoint trained on another observation
                    print(f"{label:18} {policy}: skipped ({exc})", flush=True)
                    break
                row = {"task": label, "policy": policy.split("/")[-1], "filter": safety}
                row.update(_summary_row(res))
                rows.append(row)
                print(
                    f"{label:18} {row['policy']:16} {safety or '-':8} "
                    f"success {row['success']:.2f} closest {row['closest_pair']}",
                    flush=True,
                )
    return rows


def deadlock_rows(episodes: int) -> list[dict[str, Any]]:
    """Section 2: the study's four deadlock cells, monitor against filter."""
    from formation_env.baselines.analytic import AnalyticPolicy
    from formation_env.baselines.evaluate import evaluate
    from formation_env.shapes import random_shape
    from formation_env.task.registry import V1_DEFAULTS

    rows = []
    for index in (3, 7):
        shape = random_shape(np.random.default_rng(index), n_harmonics=7)
        for spacing in ("even", "fixed"):
            base = {**V1_DEFAULTS, "shape": shape, "n_robots": 24, "spacing": spacing,
                    "dynamics": "unicycle", "max_cycles": 2400}  # fmt: skip
            variants = (
                ("monitor", {}, {}),
                ("filter", {"safety_filter": "barrier"}, {"safety_distance": 0.0}),
            )
            for name, env_changes, controller in variants:
                res = evaluate(
                    lambda env, c=controller: AnalyticPolicy(env, "robust", **c),
                    {**base, **env_changes}, episodes=episodes, backend="batch",
                )  # fmt: skip
                failed = [e["seed"] for e in res.episodes if not e["success"]]
                row = {"shape": f"random_{index}", "spacing": spacing, "safety": name}
                row.update(_summary_row(res))
                row["failed_seeds"] = failed
                rows.append(row)
                print(f"random_{index} {spacing} {name}: success {row['success']:.2f} "
                      f"failed {failed}", flush=True)  # fmt: skip
    return rows


def _fmt(x: Any, spec: str) -> str:
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else spec.format(x)


def tables(res: dict[str, Any]) -> str:
    """The two markdown tables."""
    head = ("task", "policy", "filter", "success", "time to formation (s)", "closest pair",
            "filter active")  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in res["policies"]:
        success = f"{r['success']:.2f} [{r['success_low']:.2f}, {r['success_high']:.2f}]"
        lines.append(
            f"| {r['task']} | {r['policy']} | {r['filter'] or 'off'} | {success} | "
            f"{_fmt(r['time_to_formation'], '{:.1f}')} | {_fmt(r['closest_pair'], '{:.3f}')} | "
            f"{_fmt(r['filter_active'], '{:.3f}')} |"
        )
    lines += ["", "| cell | safety | success | closest pair | failed seeds |",
              "| --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in res["deadlock"]:
        lines.append(
            f"| {r['shape']}, {r['spacing']} | {r['safety']} | {r['success']:.2f} | "
            f"{_fmt(r['closest_pair'], '{:.3f}')} | {r['failed_seeds'] or '—'} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 episodes a cell")
    parser.add_argument("--out", default=os.path.join("docs", "data", "safety_policies.json"))
    parser.add_argument("--only", choices=("policies", "deadlock"), default=None)
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    res: dict[str, Any] = {"policies": [], "deadlock": []}
    if args.only in (None, "policies"):
        res["policies"] = policy_rows(4 if args.quick else 20)
    if args.only in (None, "deadlock"):
        res["deadlock"] = deadlock_rows(4 if args.quick else 50)
    res["wall_s"] = time.perf_counter() - t0
    with atomic_path(args.out) as tmp:
        tmp.write_text(json.dumps(res, indent=1) + "\n")
    print(tables(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
