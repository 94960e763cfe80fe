"""Multi-seed report of the PPO runs on the formation tasks (v1, v2), as MARL papers report it.

Run: ``python -m formation_env.training.seed_report --root runs/v1 --out docs/figures/training``.

Every run folder ``ROOT/<task>__<variant>__s<seed>`` (written by ``formation-env train
--run-name ...``) is one training seed of one configuration. Its ``final.zip`` is played
by the evaluation harness (:func:`formation_env.baselines.evaluate.evaluate`) on the
held-out episode seeds ``0 … E−1`` (training never resets from integer seeds; its periodic
evaluation uses 900 000+), and so is the reference policy (``robust``). Across training
seeds the report gives, per metric, the mean with a 95 % bootstrap interval and the
interquartile mean (IQM) with its own bootstrap interval, as rliable recommends for few
runs (Agarwal et al., 2021); the intervals are ``scipy.stats.bootstrap``'s percentile
intervals over the training seeds. The checkpoint to ship is the **median** seed's: the
run whose success (then final spacing error) is the median of the seeds, not the best.

A run's held-out evaluation is kept in ``RUN/heldout_eval_<E>.json`` and reused while
``final.zip`` is unchanged. It writes ``OUT/seed_report.json`` (every per-seed record),
the learning curves ``OUT/curves_<task>.png`` (the periodic evaluation across seeds,
mean ± one standard deviation, against robot-steps and against wall-clock time) and
prints the markdown tables of ``docs/training.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "REPORT_METRICS",
    "RUN_NAME",
    "VARIANT_LABELS",
    "seed_stats",
    "find_runs",
    "evaluate_run",
    "median_seed",
    "LEGACY_EVAL_COLUMNS",
    "read_curve",
    "time_to_success",
    "plot_curves",
    "markdown_tables",
    "nan_to_none",
    "fmt_number",
    "main",
]

#: the harness metrics reported across seeds (success is the harness's per-episode success)
REPORT_METRICS: tuple[str, ...] = (
    "success_rate",
    "final_spacing_error",
    "spacing_error",
    "final_mean_distance",
    "min_pair_distance",
)
#: a run folder's name: task, variant, training seed
RUN_NAME = re.compile(r"^(?P<task>[^_]+(?:_v\d+)?)__(?P<variant>[^_]+)__s(?P<seed>\d+)$")


def seed_stats(values: Sequence[float], seed: int = 0) -> dict[str, float]:
    """Mean and IQM across training seeds, each with a 95 % percentile-bootstrap interval.

    Why the IQM: with 3–5 runs the mean is pulled by one outlying seed and the median
    ignores most of them; the mean of the middle 50 % is what rliable recommends. Values
    that are all equal (a bootstrap of no spread) get a zero-width interval.

    Args:
        values: one value per training seed (``NaN``: undefined for that seed, dropped).
        seed: seed of the bootstrap's resampling.

    Returns:
        ``mean, mean_low, mean_high, iqm, iqm_low, iqm_high, n``.
    """
    from scipy import stats

    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=np.float64)
    if x.size == 0:
        keys = ("mean", "mean_low", "mean_high", "iqm", "iqm_low", "iqm_high")
        return {**dict.fromkeys(keys, float("nan")), "n": 0}

    def iqm(a: Any, axis: int = -1) -> Any:
        return stats.trim_mean(a, 0.25, axis=axis)

    out: dict[str, float] = {"mean": float(x.mean()), "iqm": float(iqm(x)), "n": int(x.size)}
    for name, fn in (("mean", np.mean), ("iqm", iqm)):
        if x.size < 2 or np.ptp(x) == 0.0:
            out[f"{name}_low"] = out[f"{name}_high"] = out[name]
            continue
        res = stats.bootstrap(
            (x,),
            fn,
            n_resamples=4000,
            confidence_level=0.95,
            method="percentile",
            rng=np.random.default_rng(seed),
        )
        out[f"{name}_low"] = float(res.confidence_interval.low)
        out[f"{name}_high"] = float(res.confidence_interval.high)
    return out


def find_runs(root: str | os.PathLike[str]) -> dict[tuple[str, str], dict[int, Path]]:
    """``{(task, variant): {seed: run folder}}`` of the finished runs under ``root``."""
    out: dict[tuple[str, str], dict[int, Path]] = {}
    for d in sorted(Path(root).iterdir()):
        m = RUN_NAME.match(d.name)
        if m and (d / "final.zip").is_file():
            out.setdefault((m["task"], m["variant"]), {})[int(m["seed"])] = d
    return out


def _mean_or_nan(episodes: Sequence[Mapping[str, Any]], key: str) -> float:
    vals = [e[key] for e in episodes if e.get(key) is not None]
    if key == "success":
        vals = [float(bool(v)) for v in vals]
    return float(np.mean(vals)) if vals else float("nan")


def evaluate_run(
    policy: str, task: Any, episodes: int, max_cycles: int | None = None
) -> dict[str, float]:
    """One policy on the held-out seeds ``0 … episodes−1``: the means of the report metrics.

    ``spacing_error`` (after formation) is averaged over the formed episodes only, as the
    harness defines it; ``final_spacing_error`` over all of them.
    """
    from formation_env.baselines.evaluate import evaluate

    res = evaluate(policy, task, seeds=list(range(episodes)), max_cycles=max_cycles)
    rec = {"success_rate": _mean_or_nan(res.episodes, "success")}
    for key in REPORT_METRICS[1:]:
        rec[key] = _mean_or_nan(res.episodes, key)
    rec["eval_wall_s"] = float(res.wall_time)
    return rec


def median_seed(records: Mapping[int, Mapping[str, float]]) -> int:
    """The training seed whose run is the median one: sorted by success (descending), then
    by final spacing error (ascending), the middle run (the lower middle for an even count)."""
    order = sorted(
        records,
        key=lambda s: (-records[s]["success_rate"], records[s]["final_spacing_error"], s),
    )
    return order[(len(order) - 1) // 2]


def time_to_success(curve: Mapping[str, np.ndarray], threshold: float = 0.9) -> dict[str, float]:
    """Robot-steps and wall-clock seconds (learning and periodic evaluation) at the first
    periodic evaluation with success ≥ ``threshold`` (``NaN``: never reached).

    Why: steps per second alone rewards a learner that is fast and learns nothing; what a
    user waits for is a working policy.
    """
    ok = np.nonzero(np.asarray(curve.get("success_rate", [])) >= threshold)[0]
    if ok.size == 0:
        return {"steps_to_90": float("nan"), "wall_to_90_s": float("nan")}
    i = int(ok[0])
    return {"steps_to_90": float(curve["timesteps"][i]), "wall_to_90_s": float(curve["wall_s"][i])}


#: columns of an ``eval.csv`` written before the periodic evaluation ran through the
#: harness (it had ``mean_reward``), renamed to the harness's keys where the quantity is
#: the same (the other old columns, ``spring_error`` and ``mean_reward``, stay as they are)
LEGACY_EVAL_COLUMNS: dict[str, str] = {"spacing_error": "final_spacing_error"}


def read_curve(run: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """A run's periodic evaluation (``RUN/eval.csv``, or that file's own path) as column
    arrays, under the harness's keys (:mod:`formation_env.baselines.evaluate`).

    Why the renaming: the files of older runs called the final link error
    ``spacing_error``, which the harness's keys give to the mean after formation. The RLlib
    recipe's file counts ``robot_steps`` and ``train_wall_s`` (the iterations' wall time,
    no evaluation); they are also given as ``timesteps`` and ``wall_s``.
    """
    path = Path(run)
    if path.is_dir():
        path = path / "eval.csv"
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    cols = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    if "mean_reward" in cols and "mean_return" not in cols:  # an older run's file
        cols = {LEGACY_EVAL_COLUMNS.get(k, k): v for k, v in cols.items()}
    if "robot_steps" in cols and "timesteps" not in cols:  # the RLlib recipe's file
        cols["timesteps"] = cols["robot_steps"]
        if "train_wall_s" in cols:
            cols["wall_s"] = cols["train_wall_s"]
    return cols


def plot_curves(
    curves: Mapping[str, Sequence[Mapping[str, np.ndarray]]],
    path: str | os.PathLike[str],
    title: str,
    reference: Mapping[str, float] | None = None,
    wall_label: str = "wall-clock (s, learn + periodic eval)",
) -> None:
    """Success and final spacing error of the periodic evaluation across seeds (success:
    mean ± 1 std; the error: geometric mean ×/÷ geometric std, on a log axis), against
    robot-steps and against wall-clock time (one line per variant; ``wall_label`` says
    which wall time the curves' ``wall_s`` is)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), constrained_layout=True)
    for label, runs in curves.items():
        runs = [r for r in runs if r]
        if not runs:
            continue
        for col, xkey in enumerate(("timesteps", "wall_s")):
            grid = np.linspace(0.0, min(float(r[xkey].max()) for r in runs), 60)
            for row, ykey in enumerate(("success_rate", "final_spacing_error")):
                if not all(ykey in r for r in runs):
                    continue
                ys = np.stack([np.interp(grid, r[xkey], r[ykey]) for r in runs])
                ax = axes[row, col]
                if ykey == "success_rate":  # a rate: mean ± std, kept in [0, 1]
                    m, s = ys.mean(axis=0), ys.std(axis=0)
                    low, high = np.clip(m - s, 0.0, 1.0), np.clip(m + s, 0.0, 1.0)
                else:  # an error on a log axis: geometric mean ×/÷ geometric std
                    logs = np.log(np.maximum(ys, 1e-12))
                    m = np.exp(logs.mean(axis=0))
                    low, high = m / np.exp(logs.std(axis=0)), m * np.exp(logs.std(axis=0))
                (line,) = ax.plot(grid, m, label=f"{label} ({len(runs)} seeds)")
                ax.fill_between(grid, low, high, alpha=0.2, color=line.get_color())
    for row, ykey in enumerate(("success_rate", "final_spacing_error")):
        for col, xlabel in enumerate(("robot-steps", wall_label)):
            ax = axes[row, col]
            ax.set_xlabel(xlabel)
            ax.set_ylabel(
                "success (32 held-out seeds)" if row == 0 else "final link error along the curve"
            )
            if reference and ykey in reference:
                ax.axhline(reference[ykey], color="k", ls="--", lw=1, label="reference (robust)")
            if row == 1:
                ax.set_yscale("log")
                ax.set_ylim(bottom=1e-4)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(title)
    tmp = Path(path).with_name(f".{Path(path).stem}.part.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def fmt_number(value: float, digits: int) -> str:
    """``value`` with ``digits`` decimals, or in scientific notation when that would show 0."""
    if not np.isfinite(value):
        return "—"
    if value != 0.0 and abs(value) < 0.5 * 10.0**-digits:
        return f"{value:.1e}"
    return f"{value:.{digits}f}"


def _fmt(stats: Mapping[str, float], digits: int) -> str:
    if not stats["n"]:
        return "—"
    f = f"{{:.{digits}f}}"
    return (
        f"{f.format(stats['mean'])} [{f.format(stats['mean_low'])}, {f.format(stats['mean_high'])}]"
        f" / {f.format(stats['iqm'])}"
    )


_DIGITS = {
    "success_rate": 2,
    "final_spacing_error": 4,
    "spacing_error": 4,
    "final_mean_distance": 4,
    "min_pair_distance": 3,
}


#: display names of the run variants (the middle part of a run folder's name)
VARIANT_LABELS = {
    "ppo": "PPO",
    "mappo": "PPO, centralised critic",
    "mixed": "PPO, mixed N",
}


def _label(variant: str) -> str:
    return VARIANT_LABELS.get(variant, f"PPO {variant}")


def _to90(rec: Mapping[str, float]) -> str:
    steps, wall = rec.get("steps_to_90", float("nan")), rec.get("wall_to_90_s", float("nan"))
    return "never" if not np.isfinite(steps) else f"{steps / 1e6:.1f}M, {wall:.0f}"


def markdown_tables(doc: Mapping[str, Any]) -> str:
    """The seed-aggregated table and the per-seed table, in markdown."""
    lines = [
        "| task | policy | seeds | " + " | ".join(REPORT_METRICS) + " | train wall (s) |",
        "| --- | --- | --- | " + " | ".join("---" for _ in REPORT_METRICS) + " | --- |",
    ]
    for key, entry in doc["groups"].items():
        task, variant = key.split("/")
        cells = [_fmt(entry["stats"][m], _DIGITS[m]) for m in REPORT_METRICS]
        walls = [r["train_wall_s"] for r in entry["seeds"].values()]
        lines.append(
            f"| {task} | {_label(variant)} | {len(entry['seeds'])} | "
            + " | ".join(cells)
            + f" | {np.mean(walls):.0f} ({min(walls):.0f}–{max(walls):.0f}) |"
        )
    for task, ref in doc["reference"].items():
        cells = [fmt_number(ref[m], _DIGITS[m]) for m in REPORT_METRICS]
        lines.append(f"| {task} | reference (robust) | — | " + " | ".join(cells) + " | — |")
    rule = " | ".join("---" for _ in REPORT_METRICS)
    head = " | ".join(REPORT_METRICS)
    lines += ["", f"| task | policy | seed | {head} | steps | wall (s) | to 90 %: steps, s |"]
    lines.append(f"| --- | --- | --- | {rule} | --- | --- | --- |")
    for key, entry in doc["groups"].items():
        task, variant = key.split("/")
        for s, r in sorted(entry["seeds"].items(), key=lambda kv: int(kv[0])):
            mark = " (median)" if int(s) == entry["median_seed"] else ""
            cells = [fmt_number(r[m], _DIGITS[m]) for m in REPORT_METRICS]
            lines.append(
                f"| {task} | {_label(variant)} | {s}{mark} | "
                + " | ".join(cells)
                + f" | {r['timesteps'] / 1e6:.1f}M | {r['train_wall_s']:.0f} | {_to90(r)} |"
            )
    return "\n".join(lines)


def nan_to_none(x: Any) -> Any:
    """``NaN`` → ``None`` all through ``x`` (strict JSON has no NaN)."""
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: nan_to_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [nan_to_none(v) for v in x]
    return x


def _none_to_nan(x: Any) -> Any:
    if x is None:
        return float("nan")
    if isinstance(x, dict):
        return {k: _none_to_nan(v) for k, v in x.items()}
    return x


def main(argv: list[str] | None = None) -> int:
    """Evaluate every run under ``--root``, write the JSON and figures, print the tables."""
    from formation_env.training.policy import read_extras

    p = argparse.ArgumentParser(prog="python -m formation_env.training.seed_report")
    p.add_argument("--root", required=True, help="folder of the run folders")
    p.add_argument("--out", required=True, help="folder of the JSON and the figures")
    p.add_argument("--episodes", type=int, default=100, help="held-out episode seeds 0..E-1")
    p.add_argument("--tables-only", action="store_true", help="reuse OUT/seed_report.json")
    ns = p.parse_args(argv)
    out = Path(ns.out)
    out.mkdir(parents=True, exist_ok=True)
    json_path = out / "seed_report.json"
    if ns.tables_only:
        print(markdown_tables(_none_to_nan(json.loads(json_path.read_text()))))
        return 0
    runs = find_runs(ns.root)
    doc: dict[str, Any] = {"episodes": ns.episodes, "groups": {}, "reference": {}}
    for (task, variant), seeds in runs.items():
        if task not in doc["reference"]:
            doc["reference"][task] = evaluate_run("robust", task, ns.episodes)
        recs: dict[int, dict[str, float]] = {}
        for s, d in seeds.items():
            cache = d / f"heldout_eval_{ns.episodes}.json"
            if cache.is_file() and cache.stat().st_mtime >= (d / "final.zip").stat().st_mtime:
                recs[s] = _none_to_nan(json.loads(cache.read_text()))
                recs[s].update(time_to_success(read_curve(d)))
                continue
            rec = evaluate_run(f"ppo:{d / 'final.zip'}", task, ns.episodes)
            extras = read_extras(d / "final.zip")
            rec["train_wall_s"] = float(extras.get("train_wall_s", float("nan")))
            rec["timesteps"] = float(extras.get("num_timesteps", 0))
            rec["run"] = d.name
            rec.update(time_to_success(read_curve(d)))
            recs[s] = rec
            part = cache.with_name(f".{cache.name}.part")
            part.write_text(json.dumps(nan_to_none(rec)))
            os.replace(part, cache)
            print(f"{task} {variant} s{s}: {rec}", flush=True)
        stats = {m: seed_stats([r[m] for r in recs.values()]) for m in REPORT_METRICS}
        doc["groups"][f"{task}/{variant}"] = {
            "seeds": {str(s): r for s, r in recs.items()},
            "stats": stats,
            "median_seed": median_seed(recs),
        }
    tmp = json_path.with_name(".seed_report.json.part")
    tmp.write_text(json.dumps(nan_to_none(doc), indent=1))
    os.replace(tmp, json_path)
    for task in sorted({k[0] for k in runs}):
        curves = {v: [read_curve(d) for d in s.values()] for (t, v), s in runs.items() if t == task}
        ref = doc["reference"][task]
        plot_curves(
            curves,
            out / f"curves_{task}.png",
            f"{task}: periodic evaluation across training seeds (band: ± 1 std)",
            {k: ref[k] for k in ("success_rate", "final_spacing_error")},
        )
    print(markdown_tables(doc))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
