"""The formation study: the reference and the paper law on every shape, swarm size, spacing
and robot model, from the env's own random spawns.

Run ``python -m formation_env.baselines.sweep --out runs/sweep`` (about half an hour on 2 cores; add
``--quick`` for a smoke run). It writes ``sweep.json`` (every cell's summary) and
``sweep.md`` (the success tables with 95 % Wilson intervals, and the time to formation
against N on the star) atomically into ``--out``, and ``time_to_formation.png``.

Shapes: the library (:func:`formation_env.shapes.list_shapes`) and ten random 7-harmonic
contours (``random_shape(default_rng(i))``, i = 0 … 9). Episode lengths: 1200 steps
(60 s) up to N = 12, 2400 (120 s) above, as the v1 tasks. Every cell evaluates the same
episode seeds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from formation_env._atomic import atomic_path
from formation_env.baselines.analytic import AnalyticPolicy
from formation_env.baselines.evaluate import evaluate
from formation_env.task.registry import TaskSpec, tasks_with

__all__ = [
    "ABLATIONS",
    "ABLATION_TASKS",
    "SweepArgs",
    "ablation_tasks",
    "run_ablation",
    "run_sweep",
    "episode_length",
    "main",
]

#: the reference policy's additions for the v1 tasks, switched one at a time (label ->
#: ControllerParams overrides); ``default`` is the reference itself
ABLATIONS: dict[str, dict[str, Any]] = {
    "default (ring_gain 4, ring_max_extra 0.45)": {},
    "ring_gain 2": {"ring_gain": 2.0},
    "ring_gain 1": {"ring_gain": 1.0},
    "ring_max_extra 0.3": {"ring_max_extra": 0.3},
    "ring_max_extra 0.15": {"ring_max_extra": 0.15},
    "no ring law (v0 phase 2: chain springs)": {"phase2_coupling": "parameter"},
}


def ablation_tasks(specs: Iterable[TaskSpec] | None = None) -> tuple[str, ...]:
    """The names of the ablation's tasks: the registry's ``ablation`` tasks, newest version
    of each (``specs``: another task list than the registry's, for a test)."""
    return tuple(t.name for t in tasks_with("ablation", latest=True, specs=specs))


#: the tasks of the ablation, by name (:func:`ablation_tasks`)
ABLATION_TASKS: tuple[str, ...] = ablation_tasks()


@dataclass(frozen=True)
class SweepArgs:
    """What the study covers.

    Attributes:
        sizes: swarm sizes N.
        spacings: ``"even"`` and / or ``"fixed"``.
        dynamics: ``"unicycle"`` and / or ``"point"``.
        episodes: episodes (seeds 0 … episodes − 1) per cell.
        n_random: random 7-harmonic contours beside the library.
        paper_sizes: swarm sizes at which the paper law is run too (library shapes).
        scaling_sizes: the star's swarm sizes for the time-to-formation curve.
    """

    sizes: tuple[int, ...] = (3, 6, 12, 24)
    spacings: tuple[str, ...] = ("even", "fixed")
    dynamics: tuple[str, ...] = ("unicycle", "point")
    episodes: int = 50
    n_random: int = 10
    paper_sizes: tuple[int, ...] = (6,)
    scaling_sizes: tuple[int, ...] = (3, 6, 12, 24, 36, 48)


def episode_length(n_robots: int) -> int:
    """Steps per episode: 1200 up to N = 12, 2400 above (the v1 tasks' lengths)."""
    return 1200 if n_robots <= 12 else 2400


def _shapes(n_random: int) -> list[tuple[str, Any]]:
    from formation_env.shapes import get_shape, list_shapes, random_shape

    out = [(name, get_shape(name)) for name in list_shapes()]
    for i in range(n_random):
        out.append((f"random_{i}", random_shape(np.random.default_rng(i), n_harmonics=7)))
    return out


def _cell(shape: Any, n: int, spacing: str, dynamics: str, mode: str, episodes: int,
          max_cycles: int | None = None) -> dict[str, Any]:  # fmt: skip
    from formation_env.task.registry import V1_DEFAULTS

    kwargs = {**V1_DEFAULTS, "shape": shape, "n_robots": n, "spacing": spacing}
    kwargs.update(dynamics=dynamics, max_cycles=max_cycles or episode_length(n))
    res = evaluate(
        lambda env: AnalyticPolicy(env, mode), kwargs, episodes=episodes, backend="batch"
    )
    s = res.summary
    keep = ("success_rate", "success_rate_ci_low", "success_rate_ci_high", "time_to_formation",
            "spacing_error", "slot_error", "min_pair_distance", "final_mean_distance")  # fmt: skip
    out = {k: s[k] for k in keep}
    ttf = [e["time_to_formation"] for e in res.episodes]
    out["ttf_median"] = float(np.median([np.inf if t is None else t for t in ttf]))
    out["wall_s"] = res.wall_time
    return out


def run_sweep(args: SweepArgs, progress: bool = True) -> dict[str, Any]:
    """Every cell of the study; ``{"cells": [...], "scaling": [...]}``."""
    from formation_env._progress import progress_bar

    shapes = _shapes(args.n_random)
    plan = [
        (name, shape, n, sp, dyn, "robust")
        for name, shape in shapes
        for n in args.sizes
        for sp in args.spacings
        for dyn in args.dynamics
    ]
    plan += [
        (name, shape, n, sp, "unicycle", "paper")
        for name, shape in shapes
        if not name.startswith("random_")
        for n in args.paper_sizes
        for sp in args.spacings
    ]
    cells = []
    for name, shape, n, sp, dyn, mode in progress_bar(plan, desc="cells", enabled=progress):
        row = {"shape": name, "n_robots": n, "spacing": sp, "dynamics": dyn, "mode": mode}
        row.update(_cell(shape, n, sp, dyn, mode, args.episodes))
        cells.append(row)
    from formation_env.shapes import get_shape

    star = get_shape("star")
    scaling = []
    for n in progress_bar(args.scaling_sizes, desc="scaling", enabled=progress):
        row = {"n_robots": n, "max_cycles": 2400}
        row.update(_cell(star, n, "even", "unicycle", "robust", args.episodes, 2400))
        scaling.append(row)
    return {"args": args.__dict__, "cells": cells, "scaling": scaling}


def run_ablation(episodes: int = 50, progress: bool = True) -> list[dict[str, Any]]:
    """Each addition of :data:`ABLATIONS` on each v1 task of :data:`ABLATION_TASKS`."""
    from formation_env._progress import progress_bar

    rows = []
    plan = [(label, task) for label in ABLATIONS for task in ABLATION_TASKS]
    for label, task in progress_bar(plan, desc="ablation", enabled=progress):
        overrides = ABLATIONS[label]
        res = evaluate(
            lambda env, o=overrides: AnalyticPolicy(env, "robust", **o),
            task, episodes=episodes, backend="batch",
        )  # fmt: skip
        s = res.summary
        rows.append({"variant": label, "task": task, **{k: s[k] for k in (
            "success_rate", "success_rate_ci_low", "success_rate_ci_high",
            "time_to_formation", "spacing_error", "min_pair_distance")}})  # fmt: skip
    return rows


def ablation_markdown(rows: list[dict[str, Any]]) -> str:
    """The ablation as a markdown table: success [CI] and time to formation per task."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    lines = ["| variant | " + " | ".join(tasks) + " |", "| --- |" + " --- |" * len(tasks)]
    for label in dict.fromkeys(r["variant"] for r in rows):
        cells = []
        for t in tasks:
            r = next(x for x in rows if x["variant"] == label and x["task"] == t)
            ttf = r["time_to_formation"]
            when = f", {ttf:.0f} s" if ttf is not None and math.isfinite(ttf) else ""
            cells.append(f"{_ci(r)}{when}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _ci(row: dict[str, Any]) -> str:
    return (
        f"{row['success_rate']:.2f} [{row['success_rate_ci_low']:.2f}, "
        f"{row['success_rate_ci_high']:.2f}]"
    )


def markdown(result: dict[str, Any]) -> str:
    """The study's tables: success per shape × N for each spacing, model and law."""
    cells = result["cells"]
    lines = []
    groups = sorted({(c["mode"], c["dynamics"], c["spacing"]) for c in cells})
    for mode, dyn, sp in groups:
        rows = [c for c in cells if (c["mode"], c["dynamics"], c["spacing"]) == (mode, dyn, sp)]
        sizes = sorted({c["n_robots"] for c in rows})
        names = list(dict.fromkeys(c["shape"] for c in rows))
        lines += [f"### {mode} law, {dyn}s, {sp} spacing", ""]
        lines.append("| shape | " + " | ".join(f"N = {n}" for n in sizes) + " |")
        lines.append("| --- |" + " --- |" * len(sizes))
        for name in names:
            by_n = {c["n_robots"]: c for c in rows if c["shape"] == name}
            lines.append(f"| {name} | " + " | ".join(_ci(by_n[n]) for n in sizes) + " |")
        worst = min(c["success_rate"] for c in rows)
        lines += ["", f"Lowest success: {worst:.2f}.", ""]
    lines += ["### Time to formation on the star, even spacing, unicycles (2400 steps)", ""]
    lines += ["| N | success | median time to formation (s) | mean | slot error |"]
    lines += ["| --- | --- | --- | --- | --- |"]
    for r in result["scaling"]:
        lines.append(
            f"| {r['n_robots']} | {_ci(r)} | {r['ttf_median']:.1f} | "
            f"{r['time_to_formation']:.1f} | {r['slot_error']:.4f} |"
        )
    return "\n".join(lines) + "\n"


def _atomic_write(path: str, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def plot_scaling(result: dict[str, Any], path: str) -> None:
    """Median time to formation against N, with the ring Laplacian's N² trend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in result["scaling"] if math.isfinite(r["ttf_median"])]
    n = np.array([r["n_robots"] for r in rows], dtype=float)
    t = np.array([r["ttf_median"] for r in rows])
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.plot(n, t, "o-", label="median time to formation")
    if len(n) >= 2:
        c = float(np.sum(t * n**2) / np.sum(n**4))
        grid = np.linspace(n.min(), n.max(), 100)
        ax.plot(grid, c * grid**2, "--", label=f"{c:.3f}·N²")
    ax.axhline(120.0 - 5.0, color="grey", lw=0.8, label="latest start of the 5 s window")
    ax.set_xlabel("N (star, even spacing, unicycles)")
    ax.set_ylabel("seconds")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m formation_env.baselines.sweep``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="runs/sweep")
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--quick", action="store_true", help="3 episodes, N = 3 and 6, 1 random")
    p.add_argument("--ablation", action="store_true", help="only the ablation of the ring law")
    a = p.parse_args(argv)
    if a.ablation:
        os.makedirs(a.out, exist_ok=True)
        rows = run_ablation(3 if a.quick else a.episodes)
        _atomic_write(os.path.join(a.out, "ablation.json"), json.dumps(rows, indent=1))
        text = ablation_markdown(rows)
        _atomic_write(os.path.join(a.out, "ablation.md"), text)
        print(text)
        return 0
    args = SweepArgs(episodes=a.episodes)
    if a.quick:
        args = SweepArgs(sizes=(3, 6), episodes=3, n_random=1, scaling_sizes=(3, 6))
    os.makedirs(a.out, exist_ok=True)
    t0 = time.perf_counter()
    result = run_sweep(args)
    result["wall_s"] = time.perf_counter() - t0
    _atomic_write(os.path.join(a.out, "sweep.json"), json.dumps(result, indent=1))
    _atomic_write(os.path.join(a.out, "sweep.md"), markdown(result))
    plot_scaling(result, os.path.join(a.out, "time_to_formation.png"))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
