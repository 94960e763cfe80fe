"""Swarm-size transfer: a policy trained at one N, played at other N, against the reference.

Run: ``python -m formation_env.training.transfer_report --sizes 3 6 12 24 48 --episodes 30
--policy "PPO (N=6)=ppo:training/checkpoints/star6_v1.zip" --policy robust
--out docs/figures/training``.

Why it can: the observation is per robot and local (its pose relative to the curve, its
two nearest neighbours, the link errors to the robots ahead and behind along the curve),
and one policy acts for every robot, so the network is the same at any N. What changes
with N is the task: the even gap P/N and its 10 % tolerance shrink as 1/N, and the
neighbours come within sensing range. The task is ``Star6-v1`` with ``n_robots = N``;
the episode is the task's 60 s up to N = 12 and 120 s from N = 24 on (as
``Star24-v1``), since the reference needs longer to spread more robots.

It writes ``OUT/transfer.json`` and ``OUT/transfer.png`` (success and final link error
against N, one line per policy) and prints the markdown table.

With ``--shapes ellipse star heart ...`` it plays the policies instead on library shapes
with the ``RandomShape-v1`` setting (5 unicycles, even spacing, 60 s): how a policy
trained on random shapes does on shapes it never saw (``OUT/shapes.json``).
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = [
    "episode_steps",
    "transfer_task",
    "shape_task",
    "run_transfer",
    "plot_transfer",
    "markdown_table",
    "main",
]


def episode_steps(n_robots: int) -> int:
    """Episode length at N robots: 1200 steps (60 s) up to 12 robots, 2400 beyond."""
    return 1200 if n_robots <= 12 else 2400


def transfer_task(n_robots: int, base: str = "star6_v1") -> dict[str, Any]:
    """The env keyword arguments of ``base`` with ``n_robots`` robots and its episode length."""
    from formation_env.task.registry import get_task

    kw = dict(get_task(base).env_kwargs)
    kw["n_robots"] = int(n_robots)
    kw["max_cycles"] = episode_steps(n_robots)
    return kw


def shape_task(shape: str, base: str = "randomshape_v1") -> dict[str, Any]:
    """The env keyword arguments of ``base`` (a random-shape task) on one library shape."""
    from formation_env.task.registry import get_task

    kw = dict(get_task(base).env_kwargs)
    kw.pop("shape_sampler", None)
    kw["shape"] = shape
    return kw


def run_transfer(
    policies: Mapping[str, str], tasks: Mapping[str, Mapping[str, Any]], episodes: int
) -> dict[str, dict[str, dict[str, float]]]:
    """``{label: {task key: metrics}}`` of every policy spec on every task, seeds ``0 … E−1``."""
    from formation_env.training.seed_report import evaluate_run

    out: dict[str, dict[str, dict[str, float]]] = {}
    for label, spec in policies.items():
        out[label] = {}
        for key, task in tasks.items():
            rec = evaluate_run(spec, dict(task), episodes)
            out[label][key] = rec
            print(f"{label} {key}: {rec}", flush=True)
    return out


def plot_transfer(results: Mapping[str, Mapping[str, Mapping[str, float]]], path: Path) -> None:
    """Success and final link error against N (log axis), one line per policy."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for label, by_n in results.items():
        ns = sorted(int(n) for n in by_n)
        for ax, key in zip(axes, ("success_rate", "final_spacing_error")):
            ax.plot(ns, [by_n[str(n)][key] for n in ns], marker="o", label=label)
    for ax, ylabel in zip(axes, ("success", "final link error along the curve")):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("robots N (star, even spacing)")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[1].set_yscale("log")
    axes[0].legend(fontsize=8)
    fig.suptitle("Transfer across swarm sizes (Star6-v1 with N robots)")
    tmp = path.with_name(f".{path.stem}.part.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def markdown_table(
    results: Mapping[str, Mapping[str, Mapping[str, float]]], axis: str = "N"
) -> str:
    """One row per (task, policy): success, final link error, final distance, closest approach."""
    from formation_env.training.seed_report import fmt_number

    lines = [
        f"| {axis} | policy | success | final link error | final mean distance "
        "| min pair distance |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    keys = list(dict.fromkeys(k for by_n in results.values() for k in by_n))
    for n in keys:
        for label, by_n in results.items():
            r = by_n.get(str(n))
            if r is None:
                continue
            link, dist = r["final_spacing_error"], r["final_mean_distance"]
            lines.append(
                f"| {n} | {label} | {r['success_rate']:.2f} | {fmt_number(link, 4)} | "
                f"{fmt_number(dist, 4)} | {r['min_pair_distance']:.3f} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Evaluate, write the JSON and the plot, print the table."""
    from formation_env.training.seed_report import nan_to_none

    p = argparse.ArgumentParser(prog="python -m formation_env.training.transfer_report")
    p.add_argument("--policy", action="append", required=True, help="LABEL=SPEC or SPEC")
    p.add_argument("--sizes", type=int, nargs="+", default=[3, 6, 12, 24, 48])
    p.add_argument("--shapes", nargs="+", default=None, help="library shapes instead of sizes")
    p.add_argument("--episodes", type=int, default=30)
    p.add_argument("--out", required=True)
    ns = p.parse_args(argv)
    if any(n < 1 for n in ns.sizes):
        p.error(f"--sizes must be >= 1, got {ns.sizes}")
    policies = {}
    for item in ns.policy:
        label, _, spec = item.rpartition("=")
        policies[label or spec] = spec
    out = Path(ns.out)
    out.mkdir(parents=True, exist_ok=True)
    if ns.shapes:
        tasks = {name: shape_task(name) for name in ns.shapes}
    else:
        tasks = {str(n): transfer_task(n) for n in ns.sizes}
    results = run_transfer(policies, tasks, ns.episodes)
    name = "shapes" if ns.shapes else "transfer"
    doc = {"episodes": ns.episodes, "tasks": list(tasks), "policies": policies, "results": results}
    tmp = out / f".{name}.json.part"
    tmp.write_text(json.dumps(nan_to_none(doc), indent=1))
    os.replace(tmp, out / f"{name}.json")
    if not ns.shapes:
        plot_transfer(results, out / "transfer.png")
    print(markdown_table(results, "shape" if ns.shapes else "N"))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
