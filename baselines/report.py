"""Tables, files and figures of an evaluation: text / markdown tables, JSON, CSV, plots, GIFs.

Everything here only formats :class:`~formation_env.baselines.evaluate.EvaluationResult` objects;
the
numbers come from :mod:`formation_env.baselines.evaluate`. Results are passed around as
``{task: {policy: result}}``. Figures use matplotlib's Agg backend (no display needed).
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from formation_env.baselines.evaluate import METRICS, EvaluationResult, _jsonable
from formation_env.config import TaskConfig
from formation_env.task.success import MIN_PAIR_DISTANCE, success_criterion

__all__ = [
    "Results",
    "COLUMNS",
    "SUMMARY_COLUMNS",
    "TERMINAL_COLUMNS",
    "format_table",
    "summary_table",
    "table_header",
    "write_json",
    "write_csv",
    "plot_trajectories",
    "plot_curves",
    "save_episode_gif",
    "file_stem",
    "results_markdown",
]

#: the v0 criterion (for the text of the results page)
_V0 = success_criterion(TaskConfig())

Results = Mapping[str, Mapping[str, EvaluationResult]]

#: table columns: (summary key, header, format). The headers are the metrics' names
#: wherever they are shown (terminal, results page, README), one name per metric.
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("success_rate", "success", "{:.2f}"),
    ("final_mean_distance", "final mean distance", "{:.4f}"),
    ("final_max_distance", "final max distance", "{:.4f}"),
    ("time_to_formation", "time to formation (s)", "{:.1f}"),
    ("spacing_error", "spacing error", "{:.4f}"),
    ("slot_error", "slot error (Hungarian)", "{:.4f}"),
    ("saturated_spring_error", "spring error", "{:.4f}"),
    ("min_pair_distance", "min pair distance", "{:.3f}"),
    ("collisions", "collisions", "{:.2f}"),
    ("control_effort", "effort", "{:.3f}"),
    ("saturated_fraction", "saturated", "{:.3f}"),
    ("mean_return", "return", "{:.0f}"),
    ("spacing_cv", "spacing CV", "{:.2f}"),
)

#: the columns a task with a safety filter adds to every table (:func:`format_table`)
SAFETY_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("safety_intervention_rate", "filter active", "{:.3f}"),
    ("safety_correction", "filter correction (m/s)", "{:.3f}"),
)

_BY_KEY = {key: (key, header, fmt) for key, header, fmt in COLUMNS}
#: the summary table: what ``evaluate`` prints, the top of the results page and the
#: README's table (all three come from :func:`summary_table`; the files hold every column
#: of :data:`COLUMNS`)
SUMMARY_COLUMNS: tuple[tuple[str, str, str], ...] = tuple(
    _BY_KEY[k]
    for k in (
        "success_rate",
        "time_to_formation",
        "spacing_error",
        "slot_error",
        "final_mean_distance",
        "min_pair_distance",
    )
)
#: former name of :data:`SUMMARY_COLUMNS`
TERMINAL_COLUMNS = SUMMARY_COLUMNS
#: the columns of the summary table that carry a 95 % interval (the rest: means)
SUMMARY_CI: tuple[str, ...] = ("success_rate",)


def file_stem(text: str) -> str:
    """A file-name-safe version of a task or policy label."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


def _cell(summary: Mapping[str, float], key: str, fmt: str, ci: bool) -> str:
    m = summary.get(key, math.nan)
    if m is None or not math.isfinite(m):
        return "—"
    text = fmt.format(m)
    if ci:
        lo, hi = summary.get(f"{key}_ci_low"), summary.get(f"{key}_ci_high")
        if lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi):
            text += f" [{fmt.format(lo)}, {fmt.format(hi)}]"
    if key == "time_to_formation":
        text += f" (n={int(summary.get('n_formed', 0))})"
    return text


def format_table(
    results: Results,
    markdown: bool = False,
    ci: bool | Sequence[str] = True,
    columns: Sequence[tuple[str, str, str]] = COLUMNS,
) -> str:
    """One row per (task, policy): the aggregates with their 95 % intervals.

    Args:
        results: ``{task: {policy: result}}``.
        markdown: a markdown table instead of aligned text.
        ci: append ``[low, high]`` to every mean (True), to none (False) or to the
            columns named.
        columns: ``(summary key, header, format)`` of each column; where a result ran
            with a safety filter, :data:`SAFETY_COLUMNS` follow (``—`` for the others).
    """
    filtered = any(
        "safety_intervention_rate" in res.summary for by in results.values() for res in by.values()
    )
    if filtered:
        columns = (*columns, *SAFETY_COLUMNS)
    header = table_header(columns)
    rows = []
    for task, by_policy in results.items():
        for pol, res in by_policy.items():
            s = res.summary
            cells = [_cell(s, k, f, ci if isinstance(ci, bool) else k in ci) for k, _, f in columns]
            rows.append([task, pol, str(int(s["n_episodes"]))] + cells)
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines) + "\n"
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)
    ]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*header), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*r) for r in rows]
    return "\n".join(lines) + "\n"


def table_header(columns: Sequence[tuple[str, str, str]] = SUMMARY_COLUMNS) -> list[str]:
    """The header cells of :func:`format_table` with these columns."""
    return ["task", "policy", "episodes"] + [h for _, h, _ in columns]


def summary_table(results: Results, markdown: bool = False) -> str:
    """The summary table: printed by ``evaluate``, on the results page and in the README.

    Why one function: the three show the same columns under the same names, so a reader
    can put the terminal output beside the README and compare row by row.
    """
    return format_table(results, markdown=markdown, ci=SUMMARY_CI, columns=SUMMARY_COLUMNS)


def write_json(results: Results, path: str, extra: Mapping[str, Any] | None = None) -> None:
    """All summaries and episode records as JSON (non-finite numbers as ``null``)."""
    doc: dict[str, Any] = {
        "results": {t: {p: r.to_dict() for p, r in bp.items()} for t, bp in results.items()}
    }
    if extra:
        doc.update(_jsonable(dict(extra)))
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=2)
        fh.write("\n")


def write_csv(results: Results, episodes_path: str, summary_path: str) -> None:
    """Two CSV files: one row per episode, and one row per (task, policy) summary."""
    ep_fields = ["task", "policy", "seed", "success", "formed", *METRICS, "steps"]
    with open(episodes_path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=ep_fields, extrasaction="ignore")
        w.writeheader()
        for task, bp in results.items():
            for pol, res in bp.items():
                for e in res.episodes:
                    w.writerow({"task": task, "policy": pol, **{k: _csv(v) for k, v in e.items()}})
    keys = ["n_episodes", "n_formed", "success_rate", "success_rate_ci_low", "success_rate_ci_high"]
    for m in METRICS:
        keys += [m, f"{m}_ci_low", f"{m}_ci_high"]
    with open(summary_path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["task", "policy", *keys])
        for task, bp in results.items():
            for pol, res in bp.items():
                w.writerow([task, pol, *(_csv(res.summary.get(k)) for k in keys)])


def _csv(v: Any) -> Any:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return v


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trajectories(
    by_policy: Mapping[str, EvaluationResult], path: str, title: str = ""
) -> None:
    """The first episode of every policy (same seed): curve, paths, start and end poses."""
    plt = _pyplot()
    k = len(by_policy)
    fig, axes = plt.subplots(1, k, figsize=(4.2 * k, 4.4), squeeze=False)
    for ax, (pol, res) in zip(axes[0], by_policy.items()):
        traj = res.trajectory  # (T+1, N, 3)
        n = traj.shape[1]
        curve = res.shape.sample(512)
        curve = np.vstack([curve, curve[:1]])
        ax.plot(curve[:, 0], curve[:, 1], "k--", lw=1.0)
        colors = plt.cm.tab10(np.arange(n) % 10)
        for i in range(n):  # drawing only: one line per robot
            ax.plot(traj[:, i, 0], traj[:, i, 1], "-", color=colors[i], lw=0.9, alpha=0.85)
        ax.scatter(
            traj[0, :, 0], traj[0, :, 1], s=18, facecolors="none", edgecolors=colors, zorder=3
        )
        end = traj[-1]
        if res.extra.get("dynamics") == "unicycle":
            ax.quiver(
                end[:, 0],
                end[:, 1],
                np.cos(end[:, 2]),
                np.sin(end[:, 2]),
                color=colors,
                scale=22,
                width=0.007,
                zorder=4,
            )
        else:
            ax.scatter(end[:, 0], end[:, 1], s=22, color=colors, zorder=4)
        ep = res.episodes[0]
        verdict = "success" if ep["success"] else "no success"
        ax.set_title(f"{pol}: seed {ep['seed']}, {verdict}", fontsize=9)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    fig.suptitle(title or "trajectories (o: start, arrows/dots: end)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_curves(by_policy: Mapping[str, EvaluationResult], path: str, title: str = "") -> None:
    """Mean distance to the curve and mean spacing error (v1 tasks) or spring error (v0)
    over time, per policy.

    Median over episodes with the 25-75 % band (the distribution is skewed: a few
    episodes stuck far away would dominate a mean).
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 3.8))
    colors = plt.cm.tab10(np.arange(len(by_policy)) % 10)
    first = next(iter(by_policy.values()))
    spacing = "spacing_error" in first.traces  # a v1 task: its spacing error
    second = "spacing_error" if spacing else "saturated_spring_error"
    for c, (pol, res) in zip(colors, by_policy.items()):
        t = res.times
        for ax, key in zip(axes, ("mean_distance", second)):
            x = res.traces[key]  # (E, T+1)
            q25, q50, q75 = np.quantile(x, [0.25, 0.5, 0.75], axis=0)
            ax.plot(t, q50, color=c, lw=1.3, label=f"{pol} (median)")
            ax.fill_between(t, q25, q75, color=c, alpha=0.2, lw=0)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("mean distance to the curve")
    axes[0].axhline(0.05, color="gray", ls=":", lw=1)
    if spacing:
        axes[1].set_yscale("symlog", linthresh=1e-3)
        axes[1].set_ylabel("link error along the curve (mean over robots)")
    else:
        axes[1].set_ylabel("spring error min(|d − d_des|, R − d_des)")
    for ax in axes:
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    n = next(iter(by_policy.values())).summary["n_episodes"]
    fig.suptitle(title or f"median and interquartile band over {int(n)} episodes", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def save_episode_gif(
    policy: Any,
    env_kwargs: Mapping[str, Any],
    seed: int,
    path: str,
    every: int = 4,
) -> int:
    """Animate one episode of a policy (a spec or a factory ``env -> policy``) as a GIF.

    Args:
        policy: spec string or factory.
        env_kwargs: the task.
        seed: the episode seed.
        path: output ``.gif``.
        every: keep every this many steps (the GIF plays at 20 fps).

    Returns:
        The number of frames written.
    """
    from formation_env.baselines.specs import load_policy_spec
    from formation_env.baselines.tasks import make_env
    from formation_env.rendering import save_gif

    env = make_env(env_kwargs, render_mode="rgb_array")
    pol = load_policy_spec(policy, env) if isinstance(policy, str) else policy(env)
    obs, _ = env.reset(seed=int(seed))
    pol.reset(seed=int(seed))
    frames = [env.render()]
    t = 0
    while env.agents:
        obs, *_ = env.step(pol.act(obs))
        t += 1
        if t % every == 0 or not env.agents:
            frames.append(env.render())
    save_gif(frames, path, fps=20)
    env.close()
    return len(frames)


def _verdict(task: str, by_policy: Mapping[str, EvaluationResult]) -> str:
    parts = []
    for pol, res in by_policy.items():
        s = res.summary
        n = int(s["n_episodes"])
        wins = round(s["success_rate"] * n)
        parts.append(
            f"`{pol}` {wins}/{n} ({100 * s['success_rate']:.0f} %, 95 % CI "
            f"{100 * s['success_rate_ci_low']:.0f}-{100 * s['success_rate_ci_high']:.0f} %)"
        )
    return f"- **{task}**: " + "; ".join(parts) + "."


def _seed_list(episodes: Sequence[Mapping[str, Any]], limit: int = 12) -> str:
    text = ", ".join(str(e["seed"]) for e in episodes[:limit])
    return text + (", …" if len(episodes) > limit else "")


def _failures(by_policy: Mapping[str, EvaluationResult]) -> list[str]:
    """One line per policy that failed somewhere: off the curve, not spaced, formed too
    late, or too close (each episode under its first reason)."""
    lines = []
    for pol, res in by_policy.items():
        crit = success_criterion(TaskConfig.from_kwargs(**res.env_kwargs))
        failed = [e for e in res.episodes if not e["success"]]
        far = [e for e in failed if (e["final_max_distance"] or 0.0) > crit.curve_tolerance]
        close = [
            e for e in failed if e not in far and (e["min_pair_distance"] or 1.0) < crit.min_pair
        ]
        rest = [e for e in failed if e not in far and e not in close]
        unspaced = [e for e in rest if e["time_to_formation"] is None]
        late = [e for e in rest if e not in unspaced]
        bits = []
        if far:
            bits.append(f"{len(far)} not on the curve at the end (seeds {_seed_list(far)})")
        if unspaced:
            bits.append(f"{len(unspaced)} on the curve but not spaced at the end "
                        f"(seeds {_seed_list(unspaced)})")  # fmt: skip
        if late:
            bits.append(f"{len(late)} formed, but less than the last "
                        f"{crit.window} samples (seeds {_seed_list(late)})")  # fmt: skip
        if close:
            worst = min(e["min_pair_distance"] for e in close)
            bits.append(
                f"{len(close)} formed but two robots came closer than the clearance "
                f"(closest approach {worst:.3f}; seeds {_seed_list(close)})"
            )
        if bits:
            lines.append(f"  - `{pol}`: " + "; ".join(bits) + ".")
    return lines


def results_markdown(
    results: Results,
    figures: Mapping[str, Sequence[str]],
    command: str,
    reproduction: str | None = None,
    wall_time: float | None = None,
    targets: Mapping[str, float] | None = None,
) -> str:
    """The text of ``docs/results.md``.

    Args:
        results: ``{task: {policy: result}}``.
        figures: ``{task: [figure paths relative to the markdown file]}``.
        command: the command that produced it.
        reproduction: the markdown table of
            :func:`formation_env.baselines.reproduce.reproduction_markdown`.
        wall_time: seconds the evaluation took.
        targets: ``{policy: minimal success rate}`` to check (the issue's acceptance:
            ``{"reference": 0.95}``); a line per policy says whether every task met it.
    """
    first = next(iter(next(iter(results.values())).values()))
    seeds = first.seeds
    lines = [
        "# Evaluation results",
        "",
        f"Produced by `{command}`. Every policy runs on the same episode seeds "
        f"({seeds[0]}…{seeds[-1]}, {len(seeds)} per task): seed s is `env.reset(seed=s)`, the "
        "same random start positions and headings in the spawn box for every policy. "
        f"An episode lasts {first.times[-1]:.0f} s ({len(first.times) - 1} steps of "
        f"{first.extra.get('dt', 0.05)} s).",
        "",
        "## Verdict",
        "",
    ]
    for task, bp in results.items():
        lines.append(_verdict(task, bp))
        lines += _failures(bp)
    for pol, target in (targets or {}).items():
        rates = {t: bp[pol].summary["success_rate"] for t, bp in results.items() if pol in bp}
        if not rates:
            continue
        missed = [f"{t} {100 * r:.0f} %" for t, r in rates.items() if r < target]
        verdict = "met" if not missed else "**not met** (" + ", ".join(missed) + ")"
        lines.append(
            f"- Target: success ≥ {100 * target:.0f} % for `{pol}` on every task — {verdict}."
        )
    lines += [
        "",
        "**Success** (`formation_env.task.success`, the criterion the envs report): on the "
        "v1 (formation) tasks, over the last 5 s every robot is within 0.05 of the curve "
        "(unicycles; 0.02 for points) and every link along the curve within 10 % of P/N "
        "(even spacing) or within 0.04 of d_des (a chain; 0.02 for points), and no two "
        f"robots ever came closer than {MIN_PAIR_DISTANCE}; on the v0 tasks every robot is "
        f"within {_V0.curve_tolerance} of the curve at the end, and the same clearance. "
        "Intervals are 95 %: Wilson's for the success rate, Student's t for the means.",
        "",
        "## Summary",
        "",
        "What `formation-env evaluate` prints, and the README's table:",
        "",
        summary_table(results, markdown=True),
        "## Table",
        "",
        format_table(results, markdown=True),
        "Columns: *time to formation* — from when on the swarm stays formed (the success "
        "criterion's test at each sample; mean over the n episodes that got there); "
        "*spacing error* — after formation, the mean over that time of the robots' link error "
        "along the curve (arc gap to the robot ahead minus P/N or d_des; 0 for a chain's "
        "head), the quantity the criterion bounds; *slot error (Hungarian)* — MPE2 "
        "`simple_formation`'s metric: the mean distance to N slots spaced by the desired "
        "gap along the curve, "
        "after a Hungarian assignment, minimised over the slots' phase; *spring "
        "error* — after formation, the mean over that time of the robots' spring error, the mean "
        "over their two neighbour slots of `min(|d − d_des|, R − d_des)`: a neighbour beyond "
        "the sensing radius R counts R − d_des (0.4 by default), as in the env's spring reward, so "
        "robots spread around the curve out of each other's range score close to 0.4 and a "
        "perfect open chain of N robots about d_des/N (its end robots' second neighbour is "
        "2·d_des away); *min pair distance* — closest approach of two robots in the episode; "
        "*collisions* — body contacts (distance < 2·radius) per episode, each counted once; "
        "*effort* — mean squared normalised action; *saturated* — share of commands at an "
        "actuator limit; "
        "*return* — per-robot return of the env's default reward; *spacing CV* — "
        "coefficient of variation of the arc-length gaps between consecutive robots around "
        "the curve at the end (0 = spread evenly over the whole curve; a chain at d_des "
        "that covers only part of it scores high).",
        "",
        "## Figures",
        "",
    ]
    for task, paths in figures.items():
        for p in paths:
            lines.append(f"![{task}]({p})")
            lines.append("")
    if reproduction:
        lines += [
            "## The policy in the env against the direct simulation",
            "",
            "The six scenarios of `formation_env.baselines.paper`, run once through the env with "
            "`AnalyticPolicy(mode='paper')` (float32 observations, normalised actions) and "
            "once by `formation_env.baselines.paper.simulate` from the same initial state. "
            "Acceptance: the final distances agree within 10 % (or both lie below the "
            "float32 resolution, 1e-6).",
            "",
            reproduction,
        ]
    if wall_time is not None:
        lines += [f"Wall time of the whole evaluation: {wall_time:.0f} s.", ""]
    return "\n".join(lines)
