"""The learned-vs-analytic table and the learning curves of ``docs/training.md``.

Run: ``python -m formation_env.training.report --episodes 50``. Every policy (PPO checkpoints, the
paper's analytic law, the robust variant, random) is evaluated by the evaluation harness
(:func:`formation_env.baselines.evaluate.compare`) on the same held-out seeds ``0 … 49`` (training
never
resets from integer seeds; its periodic evaluation uses seeds from 900 000 on), and every
metric is printed as ``mean [95 % CI]``. Learning curves are drawn from the runs'
``eval.csv`` (the harness's keys, :mod:`formation_env.baselines.evaluate`; an older run's
columns are read too).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from formation_env.baselines.evaluate import METRICS as HARNESS_METRICS

__all__ = [
    "GENERALISATION_SHAPES",
    "ROW_METRICS",
    "fmt",
    "table_rows",
    "evaluate_rows",
    "plot_learning_curve",
    "table_header",
    "main",
]

#: the columns of the table, in the harness's order (its metric list is the one source)
ROW_METRICS: tuple[str, ...] = ("success_rate", *HARNESS_METRICS)


def fmt(summary: Mapping[str, float], key: str) -> str:
    """``mean [lo, hi]`` with a precision that suits the metric."""
    m = summary.get(key, math.nan)
    lo = summary.get(f"{key}_ci_low", math.nan)
    hi = summary.get(f"{key}_ci_high", math.nan)
    if m is None or (isinstance(m, float) and math.isnan(m)):
        return "—"
    digits = 2 if key in ("success_rate", "fraction_in_formation", "time_to_formation") else 4
    if key in ("mean_return", "collisions"):
        digits = 1 if key == "mean_return" else 2

    def f(v: float) -> str:
        return "nan" if v is None or math.isnan(v) else f"{v:.{digits}f}"

    return f"{f(m)} [{f(lo)}, {f(hi)}]"


def table_rows(task: str, results: Mapping[str, Any]) -> list[str]:
    """Markdown rows ``| task | policy | metric … |`` for ``{label: EvaluationResult}``."""
    rows = []
    for label, res in results.items():
        cells = [fmt(res.summary, k) for k in ROW_METRICS]
        rows.append(f"| {task} | {label} | " + " | ".join(cells) + " |")
    return rows


def table_header() -> list[str]:
    """The header of :func:`table_rows`."""
    return [
        "| task | policy | " + " | ".join(ROW_METRICS) + " |",
        "| --- | --- | " + " | ".join("---" for _ in ROW_METRICS) + " |",
    ]


def evaluate_rows(
    task: str | Mapping[str, Any],
    policies: Sequence[tuple[str, Any]],
    seeds: Sequence[int],
    task_label: str | None = None,
) -> tuple[list[str], dict[str, dict[str, float]]]:
    """Evaluate ``[(label, spec), …]`` on ``task`` and return markdown rows + summaries."""
    from formation_env.baselines.evaluate import evaluate

    results: dict[str, Any] = {}
    for label, spec in policies:
        results[label] = evaluate(spec, task, list(seeds), label=label)
    name = task_label or (task if isinstance(task, str) else "custom")
    return table_rows(name, results), {k: dict(v.summary) for k, v in results.items()}


def plot_learning_curve(csv_paths: Mapping[str, str | Path], out: str | Path, title: str) -> None:
    """Success rate and final distance over robot-steps, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows_of_legend = (len(csv_paths) + 2) // 3
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4 + 0.25 * rows_of_legend))
    from formation_env.training.seed_report import read_curve

    for label, path in csv_paths.items():
        cols = read_curve(path)
        if not cols:
            continue
        x = cols["timesteps"] / 1e6
        axes[0].plot(x, cols["success_rate"], marker="o", label=label)
        axes[1].semilogy(x, cols["final_mean_distance"], marker="o")
        # an older run's file has the spring error over the sensed neighbours only, which
        # equals the harness's saturated one wherever every neighbour is sensed
        spring = cols.get("final_saturated_spring_error", cols.get("spring_error"))
        if spring is not None:
            axes[2].plot(x, spring, marker="o")
    axes[0].set_ylabel("success rate (held-out seeds)")
    axes[1].set_ylabel("final mean distance")
    axes[2].set_ylabel("final spring error")
    for ax in axes:
        ax.set_xlabel("robot-steps (millions)")
        ax.grid(alpha=0.3)
    # below the plots: with many runs a legend inside an axis hides the curves
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(title)
    fig.tight_layout(rect=(0.0, 0.07 * rows_of_legend, 1.0, 1.0))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


#: library shapes the RandomShape policy is evaluated on (it trained on random draws only)
GENERALISATION_SHAPES: tuple[str, ...] = ("ellipse", "star", "heart", "blob", "rounded_rectangle")


def main(argv: list[str] | None = None) -> int:
    """Evaluate the shipped checkpoints against the baselines; print rows and JSON."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument(
        "--tasks", nargs="*", default=["ellipse5", "star6"], help="tasks with a shipped PPO"
    )
    parser.add_argument(
        "--ckpt-dir", default="training/checkpoints", help="where TASK.zip checkpoints are"
    )
    parser.add_argument("--random-ckpt", default=None, help="checkpoint trained on RandomShape")
    parser.add_argument(
        "--shapes",
        nargs="*",
        default=list(GENERALISATION_SHAPES),
        help="library shapes (5 unicycles) for the RandomShape generalisation rows",
    )
    parser.add_argument(
        "--curve",
        nargs=2,
        action="append",
        default=[],
        metavar=("OUT_PNG", "LABEL=CSV;..."),
        help="also draw a learning curve from runs' eval.csv files",
    )
    parser.add_argument("--json", default=None, help="write the summaries here")
    ns = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    for out, spec in ns.curve:
        paths = dict(item.split("=", 1) for item in spec.split(";"))
        plot_learning_curve(paths, out, Path(out).stem.replace("learning_curve_", ""))
    seeds = list(range(ns.first_seed, ns.first_seed + ns.episodes))
    lines = table_header()
    dump: dict[str, Any] = {}
    for task in ns.tasks:
        pols = [
            ("PPO", f"ppo:{ns.ckpt_dir}/{task}.zip"),
            ("paper", "paper"),
            ("reference", "reference"),
            ("random", "random"),
        ]
        rows, summ = evaluate_rows(task, pols, seeds)
        lines += rows
        dump[task] = summ
    if ns.random_ckpt:
        for shape in ns.shapes:
            kw = {"shape": shape, "n_robots": 5, "dynamics": "unicycle"}
            pols = [
                ("PPO (RandomShape)", f"ppo:{ns.random_ckpt}"),
                ("paper", "paper"),
                ("reference", "reference"),
            ]
            rows, summ = evaluate_rows(kw, pols, seeds, task_label=f"{shape}, 5 unicycles")
            lines += rows
            dump[shape] = summ
    print("\n".join(lines))
    if ns.json:
        Path(ns.json).write_text(json.dumps(dump, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
