"""The transfer protocol: any policy across swarm sizes, on the same seeds, beside the
reference (what ``formation-env transfer`` runs).

Why a protocol: a policy whose size does not depend on N can be trained at one swarm size
and played at another, and published learned formation controllers claim exactly that.
Reporting it needs the same task at every N (the registered task with ``n_robots`` changed,
its episode length re-derived by the task's own length model), the same episode seeds for
every policy and size, and the reference on the same cells. Success carries its Wilson
interval; spacing error and time to formation are over the episodes that formed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = [
    "MAX_TRANSFER_SIZE",
    "TRANSFER_METRICS",
    "check_sizes",
    "run_transfer",
    "transfer_rows",
    "transfer_table",
    "plot_transfer",
]

#: the largest swarm the protocol accepts (larger sizes belong to the benchmarks)
MAX_TRANSFER_SIZE: int = 1024
#: the summary keys a transfer row keeps, besides the success interval
TRANSFER_METRICS: tuple[str, ...] = (
    "success_rate",
    "spacing_error",
    "time_to_formation",
    "min_pair_distance",
    "final_mean_distance",
)


def check_sizes(sizes: Sequence[Any]) -> list[int]:
    """The swarm sizes as ints, in the order given.

    Raises:
        ValueError: no size, a size that is not an integer, below 1 or above
            :data:`MAX_TRANSFER_SIZE`, or a size given twice.
    """
    if not sizes:
        raise ValueError("--sizes needs at least one swarm size")
    out = []
    for s in sizes:
        try:
            n = int(str(s), 10)
        except ValueError:
            raise ValueError(f"--sizes must be integers, got {s!r}") from None
        if not 1 <= n <= MAX_TRANSFER_SIZE:
            raise ValueError(f"--sizes must lie in 1 … {MAX_TRANSFER_SIZE}, got {n}")
        if n in out:
            raise ValueError(f"--sizes gives {n} twice")
        out.append(n)
    return out


def _check_cells(task: str, sizes: Sequence[int], env_changes: Mapping[str, Any]) -> None:
    """Build every cell's config now, so that a size the task refuses (more robots than its
    perimeter holds, say) fails before the first rollout, naming the size."""
    from formation_env.config import TaskConfig

    for n in sizes:
        try:
            TaskConfig.from_kwargs(task=task, n_robots=n, **env_changes)
        except ValueError as exc:
            raise ValueError(f"{task} with {n} robots: {exc}") from None


def run_transfer(
    policies: Mapping[str, str],
    task: str,
    sizes: Sequence[int],
    seeds: Sequence[int],
    env_changes: Mapping[str, Any] | None = None,
    progress: Any = None,
) -> dict[str, dict[int, Any]]:
    """Every policy at every size on the same seeds: ``{label: {N: EvaluationResult}}``.

    Args:
        policies: label -> policy spec (``reference``, ``ppo:PATH``, ``rllib:PATH`` ...).
        task: a registered task id; each cell is it with ``n_robots = N``.
        sizes: the swarm sizes (:func:`check_sizes`).
        seeds: the episode seeds, the same for every cell.
        env_changes: further env keywords for every cell (e.g. ``safety_filter``).
        progress: called as ``progress(label, n)`` before each cell, or ``None``.
    """
    from formation_env.baselines.evaluate import evaluate

    changes = dict(env_changes or {})
    _check_cells(task, sizes, changes)
    out: dict[str, dict[int, Any]] = {}
    for label, spec in policies.items():
        out[label] = {}
        for n in sizes:
            if progress is not None:
                progress(label, n)
            kwargs = {"task": task, "n_robots": n, **changes}
            out[label][n] = evaluate(spec, kwargs, seeds=list(seeds), label=label)
    return out


def transfer_rows(results: Mapping[str, Mapping[int, Any]]) -> list[dict[str, Any]]:
    """One JSON-able row per (N, policy), sizes ascending."""
    rows = []
    sizes = sorted({n for by_n in results.values() for n in by_n})
    for n in sizes:
        for label, by_n in results.items():
            if n not in by_n:
                continue
            s = by_n[n].summary
            row: dict[str, Any] = {"n_robots": n, "policy": label, "episodes": int(s["n_episodes"])}
            for key in TRANSFER_METRICS:
                v = s.get(key)
                row[key] = None if v is None or not math.isfinite(v) else float(v)
            row["success_ci"] = [s["success_rate_ci_low"], s["success_rate_ci_high"]]
            row["n_formed"] = int(s["n_formed"])
            rows.append(row)
    return rows


def _cell(value: float | None, fmt: str) -> str:
    return "—" if value is None else fmt.format(value)


def transfer_table(rows: Sequence[Mapping[str, Any]], markdown: bool = False) -> str:
    """The table of :func:`transfer_rows` (aligned text for a terminal, or markdown)."""
    header = ["N", "policy", "success", "spacing error", "time to formation (s)", "closest pair"]
    body = []
    for r in rows:
        lo, hi = r["success_ci"]
        body.append([
            str(r["n_robots"]), r["policy"], f"{r['success_rate']:.2f} [{lo:.2f}, {hi:.2f}]",
            _cell(r["spacing_error"], "{:.4f}"), _cell(r["time_to_formation"], "{:.1f}"),
            _cell(r["min_pair_distance"], "{:.3f}"),
        ])  # fmt: skip
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
        lines += ["| " + " | ".join(b) + " |" for b in body]
        return "\n".join(lines) + "\n"
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(header)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*header), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*b) for b in body]
    return "\n".join(lines) + "\n"


def plot_transfer(rows: Sequence[Mapping[str, Any]], task: str, path: str) -> None:
    """Success, spacing error and time to formation against N, one line per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (
        ("success_rate", "success"),
        ("spacing_error", "spacing error (formed episodes)"),
        ("time_to_formation", "time to formation (s)"),
    )
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), constrained_layout=True)
    labels = list(dict.fromkeys(r["policy"] for r in rows))
    for label in labels:
        mine = [r for r in rows if r["policy"] == label]
        ns = [r["n_robots"] for r in mine]
        for ax, (key, _) in zip(axes, panels):
            ys = [math.nan if r[key] is None else r[key] for r in mine]
            ax.plot(ns, ys, marker="o", label=label)
    sizes = sorted({r["n_robots"] for r in rows})
    for ax, (_, title) in zip(axes, panels):
        ax.set_xscale("log", base=2)
        ax.set_xticks(sizes, [str(n) for n in sizes])
        ax.minorticks_off()
        ax.set_xlabel("robots N")
        ax.set_ylabel(title)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-0.03, 1.03)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Transfer across swarm sizes ({task} with N robots, the same seeds)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
