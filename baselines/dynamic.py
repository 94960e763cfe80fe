"""Metrics of the dynamic formation tasks (``Switch-v1``, ``Moving-v1``, ``Breathing-v1``).

The shared success criterion (:mod:`formation_env.task.success`) is applied at every
sample to the *present* target (the env's ``formed`` flag), and from its trace:

* **re-form time** after each switch: the time from the switch to the first formed sample
  on the new shape (``NaN`` when the swarm did not re-form before the next switch or the
  end); a switch counts as re-formed within ``limit`` seconds when that time is at most
  ``limit``;
* **fraction of time in formation** after the first formation (the first formed sample of
  the episode, for a switching task the first on the first shape);
* **tracking error** while moving: the robots' mean and largest distance to the moving
  curve and the mean link error, over the samples after the first formation;
* **cyclic order kept** across each switch: the robots' counter-clockwise order along the
  curve (the ring) when the swarm re-formed equals, up to rotation, their order just
  before the switch (robots that kept their order did not cross);
* **closest pair** throughout: the smallest distance between two robots of an episode
  (crossing robots during a switch is where collisions happen).

Run ``python -m formation_env.baselines.dynamic`` for the table of ``docs/dynamic.md``
(``--figure PATH`` also plots the formation error against time, switches marked).
The episodes run in the native vector env, one batch of swarms in lockstep, with the
reference policy (:class:`~formation_env.baselines.analytic.AnalyticPolicy`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env.task.registry import TaskSpec, tasks_with

__all__ = [
    "DYNAMIC_TASKS",
    "REFORM_LIMIT_SECONDS",
    "DynamicResult",
    "dynamic_tasks",
    "Trace",
    "run_dynamic",
    "dynamic_metrics",
    "plot_errors",
    "main",
]


def dynamic_tasks(specs: Iterable[TaskSpec] | None = None) -> tuple[str, ...]:
    """The names of the dynamic tasks: the registry's ``dynamic`` tasks (a target that
    changes during the episode), newest version of each, in the registry's order
    (``specs``: another task list than the registry's, for a test)."""
    return tuple(t.name for t in tasks_with("dynamic", latest=True, specs=specs))


#: the dynamic tasks, in the table's order (:func:`dynamic_tasks`)
DYNAMIC_TASKS: tuple[str, ...] = dynamic_tasks()
#: a switch counts as re-formed when the swarm forms within this many seconds
REFORM_LIMIT_SECONDS: float = 10.0


@dataclass(frozen=True)
class Trace:
    """Per-sample records of B episodes of T samples (sample 0 is the reset).

    Attributes:
        formed: ``(B, T)`` the criterion's per-sample test on the present target.
        curve_dist: ``(B, T)`` mean distance of the robots to the present curve.
        curve_dist_max: ``(B, T)`` largest distance of a robot to it.
        gap_error: ``(B, T)`` mean link error along the curve.
        nearest: ``(B, T)`` the closest pair at the sample.
        shape_index: ``(T,)`` the schedule's target index at each sample.
        order: ``(B, T, N)`` the ring's counter-clockwise order of the robots.
        positions: ``(T, N, 2)`` the robots of episode 0 (for the figures).
        dt: the control period.
    """

    formed: NDArray[np.bool_]
    curve_dist: NDArray[np.float64]
    curve_dist_max: NDArray[np.float64]
    gap_error: NDArray[np.float64]
    nearest: NDArray[np.float64]
    shape_index: NDArray[np.int64]
    order: NDArray[np.int64]
    positions: NDArray[np.float64]
    dt: float


@dataclass(frozen=True)
class DynamicResult:
    """The metrics of one task (see the module doc); ``NaN`` where they do not apply."""

    task: str
    episodes: int
    switches: int
    reformed_within_limit: float
    order_kept: float
    reform_time_mean: float
    reform_time_p95: float
    time_in_formation: float
    first_formation_mean: float
    tracking_error_mean: float
    tracking_error_max_p95: float
    spacing_error_mean: float
    closest_pair: float
    pairs_below_min: int


def run_dynamic(
    task: str,
    seeds: Sequence[int],
    max_cycles: int | None = None,
    mode: str = "robust",
    checkpoint: str | None = None,
) -> Trace:
    """Run a policy on ``task`` for ``seeds``, one batch, and record a trace.

    ``mode`` is the analytic policy's phase-1 law: ``"robust"`` (the reference policy) or
    ``"paper"``. ``checkpoint`` (a ``ppo:PATH`` spec) runs a trained policy instead.
    """
    from formation_env.baselines.analytic import AnalyticPolicy
    from formation_env.envs.vector_env import FormationVectorEnv
    from formation_env.task.registry import get_task

    kwargs = dict(get_task(task).env_kwargs)
    if max_cycles is not None:
        kwargs["max_cycles"] = int(max_cycles)
    env = FormationVectorEnv(len(seeds), autoreset_mode="Disabled", **kwargs)
    core = env.core
    if checkpoint is None:
        policy = AnalyticPolicy(env, mode)
    elif checkpoint.startswith("ppo:"):
        from formation_env.baselines.specs import load_policy_spec

        policy = load_policy_spec(checkpoint, None)  # acts on (B, N, obs) arrays
    else:
        raise ValueError(f"checkpoint must be a ppo:PATH spec, got {checkpoint!r}")
    obs, _ = env.reset(seed=[int(s) for s in seeds])
    policy.reset_batch(list(seeds))
    T = env.config.max_cycles + 1
    B, N = core.B, core.N
    rec = {k: np.empty((B, T)) for k in ("curve_dist", "curve_dist_max", "gap_error", "nearest")}
    formed = np.empty((B, T), dtype=bool)
    index = np.empty(T, dtype=np.int64)
    order = np.empty((B, T, N), dtype=np.int64)
    positions = np.empty((T, N, 2))

    def record(k: int) -> None:
        formed[:, k] = core.formed_run > 0
        rec["curve_dist"][:, k] = core.curve_dist.mean(axis=1)
        rec["curve_dist_max"][:, k] = core.curve_dist.max(axis=1)
        rec["gap_error"][:, k] = core.gap_error.mean(axis=1)
        rec["nearest"][:, k] = core.nb.dist[..., 0].min(axis=1) if N > 1 else np.inf
        index[k] = int(core.shape_index[0])
        order[:, k] = core.ring.order
        positions[k] = core.pos[0]

    record(0)
    for k in range(1, T):
        action = policy.act_batch(obs.reshape(B, N, -1)).reshape(B, -1)
        obs, _, _, _, _ = env.step(action)
        record(k)
    env.close()
    return Trace(formed, rec["curve_dist"], rec["curve_dist_max"], rec["gap_error"],
                 rec["nearest"], index, order, positions, env.config.dt)  # fmt: skip


def _first(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Index of the first True of each row, ``-1`` where none."""
    hit = mask.any(axis=1)
    return np.where(hit, np.argmax(mask, axis=1), -1)


def _same_cycle(a: NDArray[np.int64], b: NDArray[np.int64]) -> bool:
    """``a`` and ``b`` are the same cyclic sequence (one is a rotation of the other)."""
    k = int(np.nonzero(b == a[0])[0][0])
    return bool(np.array_equal(np.roll(b, -k), a))


def dynamic_metrics(
    task: str, trace: Trace, limit: float = REFORM_LIMIT_SECONDS, min_pair: float = 0.03
) -> DynamicResult:
    """The metrics of the module doc from one trace."""
    B, T = trace.formed.shape
    dt = trace.dt
    switch_at = np.nonzero(np.diff(trace.shape_index) != 0)[0] + 1  # first sample on a new target
    first = _first(trace.formed)  # (B,)
    times: list[float] = []
    kept: list[bool] = []
    for j, k0 in enumerate(switch_at.tolist()):
        k1 = int(switch_at[j + 1]) if j + 1 < len(switch_at) else T
        hit = _first(trace.formed[:, k0:k1])
        times.extend(np.where(hit >= 0, hit * dt, np.nan).tolist())
        for b in np.nonzero(hit >= 0)[0].tolist():
            before, after_ = trace.order[b, k0 - 1], trace.order[b, k0 + hit[b]]
            kept.append(_same_cycle(before, after_))
    rt = np.asarray(times, dtype=np.float64)
    after = np.arange(T)[None, :] >= np.where(first >= 0, first, T)[:, None]  # (B, T)
    n_after = after.sum()

    def mean_after(x: NDArray[np.float64]) -> float:
        return float((x * after).sum() / n_after) if n_after else math.nan

    worst = np.where(after, trace.curve_dist_max, -np.inf).max(axis=1)
    worst = worst[np.isfinite(worst)]
    closest = trace.nearest.min(axis=1)
    return DynamicResult(
        task=task,
        episodes=B,
        switches=int(rt.size),
        reformed_within_limit=float(np.mean(rt <= limit)) if rt.size else math.nan,
        order_kept=float(np.mean(kept)) if kept else math.nan,
        reform_time_mean=float(np.nanmean(rt)) if rt.size and np.isfinite(rt).any() else math.nan,
        reform_time_p95=float(np.nanpercentile(rt, 95)) if np.isfinite(rt).any() else math.nan,
        time_in_formation=mean_after(trace.formed.astype(np.float64)),
        first_formation_mean=float(np.nanmean(np.where(first >= 0, first * dt, np.nan)))
        if (first >= 0).any()
        else math.nan,
        tracking_error_mean=mean_after(trace.curve_dist),
        tracking_error_max_p95=float(np.percentile(worst, 95)) if worst.size else math.nan,
        spacing_error_mean=mean_after(trace.gap_error),
        closest_pair=float(closest.min()),
        pairs_below_min=int(np.sum(closest < min_pair)),
    )


def _row(r: DynamicResult) -> str:
    def f(x: float, fmt: str = ".3f") -> str:
        return "—" if not math.isfinite(x) else format(x, fmt)

    reform = "—" if r.switches == 0 else f"{f(r.reformed_within_limit, '.2f')} of {r.switches}"
    order = "—" if r.switches == 0 else f(r.order_kept, ".2f")
    return (
        f"| {r.task} | {r.episodes} | {reform} | {f(r.reform_time_mean, '.1f')} / "
        f"{f(r.reform_time_p95, '.1f')} | {order} | {f(r.time_in_formation)} | "
        f"{f(r.first_formation_mean, '.1f')} | {f(r.tracking_error_mean, '.4f')} / "
        f"{f(r.tracking_error_max_p95, '.3f')} | {f(r.spacing_error_mean, '.4f')} | "
        f"{f(r.closest_pair)} ({r.pairs_below_min} < 0.03) |"
    )


TABLE_HEADER = (
    "| task | episodes | switches re-formed ≤ 10 s | re-form time mean / p95 (s) | "
    "cyclic order kept | time in formation | first formation (s) | "
    "curve distance mean / p95 of max | link error | closest pair |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
)


def plot_errors(traces: dict[str, Trace], path: str) -> None:
    """Formation error against time, one panel per task: the robots' mean distance to the
    present curve and the mean link error relative to the desired gap's tolerance share
    (median and 10-90 % band over the episodes), the fraction of episodes formed, and the
    switch times as vertical lines. Written atomically (PNG by the extension)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from formation_env._atomic import atomic_path

    fig, axes = plt.subplots(len(traces), 1, figsize=(7.5, 2.4 * len(traces)), squeeze=False)
    for ax, (task, tr) in zip(axes[:, 0], traces.items()):
        t = np.arange(tr.formed.shape[1]) * tr.dt
        for data, label, color in ((tr.curve_dist, "mean distance to the curve", "C0"),
                                   (tr.gap_error, "mean link error", "C1")):  # fmt: skip
            lo, mid, hi = np.percentile(data, [10, 50, 90], axis=0)
            ax.fill_between(t, lo, hi, color=color, alpha=0.25, lw=0)
            ax.plot(t, mid, color=color, lw=1.2, label=label)
        ax.axhline(0.05, color="C0", ls=":", lw=0.8)
        ax.set_yscale("log")
        ax.set_ylim(1e-4, 3.0)
        ax.set_ylabel("error (units)")
        for k in (np.nonzero(np.diff(tr.shape_index) != 0)[0] + 1).tolist():
            ax.axvline(k * tr.dt, color="k", lw=1.0, ls="--")
        frac = ax.twinx()
        frac.plot(t, tr.formed.mean(axis=0), color="C2", lw=1.0, label="formed (fraction)")
        frac.set_ylim(0.0, 1.05)
        frac.set_ylabel("formed", color="C2")
        ax.set_title(f"{task}: {tr.formed.shape[0]} episodes (median, 10-90 %)", fontsize=9)
        lines = ax.get_legend_handles_labels()[0] + frac.get_legend_handles_labels()[0]
        ax.legend(lines, [h.get_label() for h in lines], fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time (s); dashed: switches; dotted: curve tolerance 0.05")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the metrics table of the dynamic tasks (and write JSON with ``--json``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(DYNAMIC_TASKS))
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--mode",
        choices=("robust", "paper"),
        default="robust",
        help="the phase-1 law: robust (the reference policy) or the paper's",
    )
    ap.add_argument(
        "--policy", default=None, help="a ppo:PATH checkpoint instead of the analytic policy"
    )
    ap.add_argument("--json", default=None, help="write the results to this JSON file")
    ap.add_argument("--figure", default=None, help="plot the errors against time (PNG)")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        print(f"error: --episodes must be >= 1, got {args.episodes}", file=sys.stderr)
        return 2
    seeds = list(range(args.seed, args.seed + args.episodes))
    results: list[dict[str, Any]] = []
    traces: dict[str, Trace] = {}
    print(TABLE_HEADER)
    for task in args.tasks:
        try:
            tr = run_dynamic(task, seeds, mode=args.mode, checkpoint=args.policy)
        except (ValueError, OSError) as exc:  # an unknown task, a bad or missing checkpoint
            print(f"error: {exc}", file=sys.stderr)
            return 2
        traces[task] = tr
        r = dynamic_metrics(task, tr)
        results.append(asdict(r))
        print(_row(r), flush=True)
    if args.figure:
        plot_errors(traces, args.figure)
    if args.json:
        from formation_env._atomic import atomic_path

        with atomic_path(args.json) as tmp:
            clean = [{k: (None if isinstance(v, float) and math.isnan(v) else v)
                      for k, v in r.items()} for r in results]  # fmt: skip
            tmp.write_text(json.dumps(clean, indent=2, allow_nan=False) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
