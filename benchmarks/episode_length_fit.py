"""Measure the reference policy's time to formation, the data of the episode-length model.

Run: ``python -m benchmarks.episode_length_fit`` (about 15 minutes on one core). Every
cell evaluates the reference policy (``evaluate("reference", ..., backend="batch")``) on
the same episode seeds with a long episode (``max_cycles`` 2400, 120 s, nearly three
times the slowest formation seen), so that the swarm forms in (almost) every episode and
``time_to_formation`` is measured rather than cut off. The cells:

* the library shapes (:func:`formation_env.shapes.list_shapes`) × N ∈ {3, 5, 6, 8, 12,
  24} × spacing ``even`` / ``fixed``, unicycles (the bulk of the fit);
* a few shapes and sizes with point robots;
* the v0 task (``spacing=None``, reach the curve);
* the star at N = 8 with a smaller and a larger spawn box and with half the speed limit,
  and chains of the circle and the star with twice the link length, which vary the
  arrival distance, the speed and the chain's length that the library cells hold fixed.

It writes ``docs/data/episode_length_fit.json`` atomically after every cell (an
interrupted run keeps what it measured; ``--resume`` skips the cells already there), and
then the fit of :mod:`formation_env.task.episode_length` against the data
(``--fit-only`` does only that, from the file).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formation_env._atomic import atomic_path

__all__ = [
    "HOLDOUT",
    "TAU",
    "FitArgs",
    "cell_plan",
    "fit",
    "fit_table",
    "holdout_shapes",
    "main",
    "measure_cell",
    "run",
    "run_holdout",
]

_DEFAULT_OUT = Path(__file__).resolve().parents[1] / "docs" / "data" / "episode_length_fit.json"


@dataclass(frozen=True)
class FitArgs:
    """What the measurement covers.

    Attributes:
        shapes: shapes of the unicycle cells (default: the whole library).
        sizes: swarm sizes N of the unicycle cells.
        spacings: ``"even"`` and / or ``"fixed"``.
        episodes: episodes (seeds 0 … episodes − 1) per cell; the batched harness costs
            about the same for 4 or 8.
        max_cycles: episode length of a formation cell (steps).
        v0_max_cycles: episode length of a v0 cell (steps).
        point_shapes: shapes of the point-robot cells.
        point_sizes: swarm sizes of the point-robot cells.
        v0_shapes: shapes of the v0 cells.
        v0_sizes: swarm sizes of the v0 cells.
        spawn_half_sizes: spawn boxes ``[-h, h]²`` of the extra star cells (N = 8).
        v_max_values: speed limits of the extra star cells (N = 8).
        chain_shapes: shapes of the extra chain cells with a longer link.
        chain_sizes: swarm sizes of those cells.
        chain_d_des: their link length ``d_des`` (the library cells use 0.1), which makes
            the chain's length, and not only N, vary.
        out: the JSON file.
    """

    shapes: tuple[str, ...] | None = None
    sizes: tuple[int, ...] = (3, 5, 6, 8, 12, 24)
    spacings: tuple[str, ...] = ("even", "fixed")
    episodes: int = 8
    max_cycles: int = 2400
    v0_max_cycles: int = 1200
    point_shapes: tuple[str, ...] = ("circle", "star", "heart")
    point_sizes: tuple[int, ...] = (3, 8, 24)
    v0_shapes: tuple[str, ...] = ("circle", "star", "spiky_star", "lshape")
    v0_sizes: tuple[int, ...] = (3, 8, 24)
    spawn_half_sizes: tuple[float, ...] = (1.5, 3.5)
    v_max_values: tuple[float, ...] = (0.5,)
    chain_shapes: tuple[str, ...] = ("circle", "star")
    chain_sizes: tuple[int, ...] = (12, 24)
    chain_d_des: float = 0.2
    out: str = field(default=str(_DEFAULT_OUT))


def _cell(shape: str, n: int, spacing: str | None, dynamics: str = "unicycle",
          spawn_half: float = 2.5, v_max: float = 1.0, d_des: float = 0.1,
          ) -> dict[str, Any]:  # fmt: skip
    return {"shape": shape, "n_robots": n, "spacing": spacing, "dynamics": dynamics,
            "spawn_half": spawn_half, "v_max": v_max, "d_des": d_des}  # fmt: skip


def cell_plan(args: FitArgs) -> list[dict[str, Any]]:
    """The cells to measure, in order (each a dict of its task parameters)."""
    from formation_env.shapes import list_shapes

    shapes = args.shapes if args.shapes is not None else tuple(list_shapes())
    plan = [_cell(s, n, sp) for s in shapes for sp in args.spacings for n in args.sizes]
    plan += [
        _cell(s, n, sp, "point") for s in args.point_shapes for sp in args.spacings
        for n in args.point_sizes
    ]  # fmt: skip
    plan += [_cell(s, n, None) for s in args.v0_shapes for n in args.v0_sizes]
    plan += [_cell("star", 8, sp, spawn_half=h) for h in args.spawn_half_sizes
             for sp in args.spacings]  # fmt: skip
    plan += [_cell("star", 8, sp, v_max=v) for v in args.v_max_values for sp in args.spacings]
    plan += [_cell(s, n, "fixed", d_des=args.chain_d_des) for s in args.chain_shapes
             for n in args.chain_sizes]  # fmt: skip
    return plan


def _key(cell: dict[str, Any]) -> tuple[Any, ...]:
    return tuple(cell.get(k, 0.1) for k in ("shape", "n_robots", "spacing", "dynamics",
                                            "spawn_half", "v_max", "d_des"))  # fmt: skip


def measure_cell(cell: dict[str, Any], args: FitArgs, shape: Any = None,
                 seeds: list[int] | None = None) -> dict[str, Any]:  # fmt: skip
    """Evaluate the reference policy on one cell; the cell with its task and its times.

    ``shape`` (a Shape) replaces the library shape the cell names; ``seeds`` the seeds
    0 … episodes − 1.

    Returns:
        The cell's parameters, the task's inputs of the model (``perimeter``, ``size``,
        ``arrival_distance``, ``d_des``, ``dt``) and per episode ``time_to_formation``
        (``None``: not formed at the end) and ``success``.
    """
    from formation_env.baselines.evaluate import evaluate
    from formation_env.shapes import get_shape
    from formation_env.task.episode_length import arrival_distance, spawn_points
    from formation_env.task.registry import V1_DEFAULTS

    shape = get_shape(cell["shape"]) if shape is None else shape
    h = float(cell["spawn_half"])
    kwargs: dict[str, Any] = {"shape": shape, "n_robots": cell["n_robots"],
                              "dynamics": cell["dynamics"], "v_max": cell["v_max"],
                              "spawn_low": (-h, -h), "spawn_high": (h, h),
                              "d_des": cell["d_des"]}  # fmt: skip
    if cell["spacing"] is None:
        kwargs["max_cycles"] = args.v0_max_cycles
    else:
        kwargs = {**V1_DEFAULTS, **kwargs, "spacing": cell["spacing"]}
        kwargs["max_cycles"] = args.max_cycles
    t0 = time.perf_counter()
    res = evaluate("reference", kwargs, seeds=seeds or list(range(args.episodes)), backend="batch")
    config = res.env_kwargs
    return {
        **cell,
        "perimeter": float(shape.perimeter),
        "size": float(shape.size),
        "arrival_distance": arrival_distance(shape, spawn_points((-h, -h), (h, h))),
        "dt": float(res.extra["dt"]),
        "max_cycles": int(config["max_cycles"]),
        "seeds": list(res.seeds),
        "time_to_formation": [
            None if e["time_to_formation"] is None else round(float(e["time_to_formation"]), 4)
            for e in res.episodes
        ],
        "success": [bool(e["success"]) for e in res.episodes],
        "wall_s": round(time.perf_counter() - t0, 2),
    }


#: the held-out check: shapes outside the library (a contour file, random EFD shapes, point
#: sets), on seeds the fit did not use; the tests' shapes and two harder ones
HOLDOUT: tuple[tuple[str, int, str], ...] = (
    ("lake", 8, "fixed"), ("random102", 8, "fixed"), ("triangle", 8, "fixed"),
    ("peanut", 8, "fixed"), ("peanut", 8, "even"), ("rough", 8, "fixed"), ("rough", 24, "even"),
)  # fmt: skip
#: the held-out episodes' seeds
HOLDOUT_SEEDS: tuple[int, ...] = tuple(range(200, 208))


def holdout_shapes() -> dict[str, Any]:
    """The held-out shapes, none of them in the library.

    ``lake``: ``docs/data/lake.csv``; ``random102``: ``random_shape(default_rng(102))``;
    ``triangle``: a triangle's outline fitted with 7 harmonics; ``peanut``: the radius
    ``1.35·(1 + 0.3 cos 2φ)``, longer than any library curve (P ≈ 9.2); ``rough``: a
    10-harmonic random shape of roughness 0.4.
    """
    from formation_env.shapes import Shape, load_shape, random_shape

    corners = 1.3 * np.array([[1.0, 0.0], [-0.5, 0.866], [-0.5, -0.866]])
    tri = np.concatenate([np.linspace(a, b, 200, endpoint=False)
                          for a, b in zip(corners, np.roll(corners, -1, axis=0))])  # fmt: skip
    phi = np.linspace(0.0, 2.0 * np.pi, 800, endpoint=False)
    r = 1.35 * (1.0 + 0.3 * np.cos(2.0 * phi))
    peanut = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
    return {
        "lake": load_shape(str(_DEFAULT_OUT.parent / "lake.csv")),
        "random102": random_shape(np.random.default_rng(102), n_harmonics=7),
        "triangle": Shape.from_points(tri, 7, name="triangle"),
        "peanut": Shape.from_points(peanut, 7, name="peanut"),
        "rough": random_shape(np.random.default_rng(7), n_harmonics=10, roughness=0.4),
    }


def run_holdout(args: FitArgs) -> list[dict[str, Any]]:
    """Measure the held-out cells and store them under ``"holdout"`` in ``args.out``."""
    shapes = holdout_shapes()
    rows = []
    for name, n, spacing in HOLDOUT:
        rec = measure_cell(_cell(name, n, spacing), args, shapes[name], list(HOLDOUT_SEEDS))
        rows.append(rec)
        print(f"held out {name} N={n} {spacing}: {rec['wall_s']:.1f} s", flush=True)
    out = Path(args.out)
    payload = json.loads(out.read_text(encoding="utf-8"))
    payload["holdout"] = rows
    _write(out, payload)
    return rows


def _write(path: Path, payload: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(payload, indent=1) + "\n", encoding="utf-8")


def run(args: FitArgs, resume: bool = False) -> dict[str, Any]:
    """Measure every cell of the plan, writing ``args.out`` after each; the payload."""
    out = Path(args.out)
    done: dict[tuple[Any, ...], dict[str, Any]] = {}
    old = json.loads(out.read_text(encoding="utf-8")) if out.exists() else {}
    kept = old.get("holdout", [])  # the held-out cells stay (run_holdout measures them)
    if resume:
        done = {_key(c): c for c in old.get("cells", [])}
    plan = cell_plan(args)
    cells: list[dict[str, Any]] = []
    meta = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(args).items()}
    meta.pop("out")
    t_all = time.perf_counter()
    for i, cell in enumerate(plan):
        if _key(cell) in done:
            cells.append(done[_key(cell)])
            continue
        rec = measure_cell(cell, args)
        cells.append(rec)
        ttf = [t for t in rec["time_to_formation"] if t is not None]
        print(
            f"[{i + 1}/{len(plan)}] {rec['shape']} N={rec['n_robots']} {rec['spacing']} "
            f"{rec['dynamics']} h={rec['spawn_half']} v={rec['v_max']}: ttf max "
            f"{max(ttf) if ttf else math.nan:.2f} s, success {np.mean(rec['success']):.2f}, "
            f"{rec['wall_s']:.1f} s",
            flush=True,
        )
        _write(out, {"args": meta, "policy": "reference", "cells": cells, "holdout": kept})
    payload = {"args": meta, "policy": "reference", "cells": cells, "holdout": kept}
    _write(out, payload)
    print(f"measured {len(plan)} cells in {time.perf_counter() - t_all:.0f} s -> {out}")
    return payload


def _task(cell: dict[str, Any]) -> Any:
    from formation_env.task.episode_length import EpisodeTask

    return EpisodeTask(
        perimeter=cell["perimeter"],
        n_robots=cell["n_robots"],
        spacing=cell["spacing"],
        arrival_distance=cell["arrival_distance"],
        d_des=cell["d_des"],
        v_max=cell["v_max"],
        dynamics=cell["dynamics"],
        dt=cell["dt"],
    )


def _times(cell: dict[str, Any]) -> np.ndarray:
    """The cell's times to formation; an episode that did not form counts as its length."""
    cap = cell["max_cycles"] * cell["dt"]
    return np.array([cap if t is None else t for t in cell["time_to_formation"]], dtype=float)


def _quantile_fit(x: np.ndarray, y: np.ndarray, tau: float, fixed: dict[int, float]) -> np.ndarray:
    """Coefficients ≥ 0 minimising the pinball loss at ``tau`` (a linear program).

    ``fixed`` pins some coefficients (index -> value); they are taken out of ``y``.
    """
    from scipy.optimize import linprog

    free = [j for j in range(x.shape[1]) if j not in fixed]
    beta = np.zeros(x.shape[1])
    for j, v in fixed.items():
        beta[j] = v
    r = y - x @ beta
    xf = x[:, free]
    m, k = xf.shape
    # variables: beta_free (k), u+ (m), u- (m); xf beta + u+ - u- = r
    cost = np.concatenate([np.zeros(k), np.full(m, tau), np.full(m, 1.0 - tau)])
    a_eq = np.hstack([xf, np.eye(m), -np.eye(m)])
    res = linprog(cost, A_eq=a_eq, b_eq=r, bounds=[(0, None)] * (k + 2 * m), method="highs")
    if not res.success:
        raise RuntimeError(f"quantile fit failed: {res.message}")
    beta[free] = res.x[:k]
    return beta


#: the quantile the constants are fitted to: high, for a default that rarely cuts an
#: episode short, yet not the slowest episode alone
TAU = 0.98
#: the arrival's weight, pinned: a straight run to the curve at the approach speed v₁. The
#: library cells share one spawn box (D varies by 0.6 between shapes), so the data cannot
#: tell ``b`` from ``a``; the star cells with a smaller and a larger box check it.
ARRIVAL_WEIGHT = 1.0


def fit(cells: list[dict[str, Any]], tau: float = TAU) -> dict[tuple[str | None, str], Any]:
    """The model's constants per (spacing, dynamics), fitted to every measured episode.

    Quantile regression at ``tau`` with coefficients ≥ 0 and the arrival weight ``b``
    pinned at :data:`ARRIVAL_WEIGHT`; the v0 task has no phase-2 terms, and v0 point
    robots (not measured) take the v0 unicycle constants at their own approach speed.
    """
    from formation_env.task.episode_length import ModelConstants, features

    def rows(spacing: str | None, dynamics: str) -> tuple[np.ndarray, np.ndarray]:
        xs, ys = [], []
        for c in cells:
            if c["spacing"] == spacing and c["dynamics"] == dynamics:
                y = _times(c)
                xs.append(np.repeat(features(_task(c))[None], len(y), axis=0))
                ys.append(y)
        return np.concatenate(xs), np.concatenate(ys)

    out: dict[tuple[str | None, str], Any] = {}
    for spacing in ("even", "fixed"):
        for dynamics in ("unicycle", "point"):
            x, y = rows(spacing, dynamics)
            beta = _quantile_fit(x, y, tau, {1: ARRIVAL_WEIGHT})
            out[(spacing, dynamics)] = ModelConstants(*beta.tolist())
    x, y = rows(None, "unicycle")
    v0 = ModelConstants(*_quantile_fit(x, y, tau, {1: ARRIVAL_WEIGHT, 2: 0.0, 3: 0.0}).tolist())
    out[(None, "unicycle")] = v0
    out[(None, "point")] = v0
    return out


def fit_table(cells: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], str]:
    """Measured against predicted, per cell, with the module's constants.

    Returns:
        ``(rows, markdown)``: per cell the slowest and the median measured time, the
        model's time, their ratio, the default episode length and the steps the slowest
        episode needed (its time plus the hold), and a markdown table of them.
    """
    from formation_env.task.episode_length import (
        default_episode_length,
        time_to_formation,
    )

    rows = []
    for c in cells:
        t = _task(c)
        y = _times(c)
        pred = time_to_formation(t)
        length = default_episode_length(t)
        hold = 1 if c["spacing"] is None else math.ceil(5.0 / c["dt"] - 1e-9)
        rows.append({
            "shape": c["shape"], "n_robots": c["n_robots"], "spacing": c["spacing"],
            "dynamics": c["dynamics"], "spawn_half": c["spawn_half"], "v_max": c["v_max"],
            "d_des": c["d_des"], "measured_max": float(y.max()),
            "measured_median": float(np.median(y)),
            "formed": sum(v is not None for v in c["time_to_formation"]),
            "episodes": len(y), "predicted": pred, "ratio": float(y.max() / pred),
            "default_steps": length,
            "needed_steps": math.ceil(float(y.max()) / c["dt"] - 1e-9) + hold,
        })  # fmt: skip
    lines = [
        "| shape | N | spacing | robots | spawn | v_max | d_des | median (s) | max (s) "
        "| model (s) | max / model | default steps | needed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['shape']} | {r['n_robots']} | {r['spacing'] or 'v0'} | {r['dynamics']} "
            f"| ±{r['spawn_half']:g} | {r['v_max']:g} | {r['d_des']:g} "
            f"| {r['measured_median']:.1f} | {r['measured_max']:.1f} "
            f"| {r['predicted']:.1f} | {r['ratio']:.2f} "
            f"| {r['default_steps']} | {r['needed_steps']} |"
        )
    worst = max(rows, key=lambda r: r["ratio"])
    short = [r for r in rows if r["needed_steps"] > r["default_steps"]]
    lines.append("")
    lines.append(
        f"worst max / model: {worst['ratio']:.3f} ({worst['shape']} N={worst['n_robots']} "
        f"{worst['spacing']} {worst['dynamics']}); cells whose slowest episode needs more "
        f"than the default: {len(short)} of {len(rows)}"
    )
    return rows, "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Command line: ``python -m benchmarks.episode_length_fit [--quick] [--resume]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(_DEFAULT_OUT))
    parser.add_argument("--episodes", type=int, default=FitArgs.episodes)
    parser.add_argument("--quick", action="store_true", help="two shapes, N = 3 and 8")
    parser.add_argument("--resume", action="store_true", help="skip cells already in --out")
    parser.add_argument("--fit-only", action="store_true", help="only fit the file's data")
    parser.add_argument(
        "--holdout", action="store_true", help="measure the held-out shapes too (after the plan)"
    )
    ns = parser.parse_args(argv)
    if ns.quick:
        args = FitArgs(shapes=("circle", "star"), sizes=(3, 8), episodes=ns.episodes,
                       point_shapes=("star",), point_sizes=(8,), v0_shapes=("star",),
                       v0_sizes=(8,), spawn_half_sizes=(), v_max_values=(),
                       chain_shapes=(), out=ns.out)  # fmt: skip
    else:
        args = FitArgs(episodes=ns.episodes, out=ns.out)
    if not ns.fit_only:
        run(args, resume=ns.resume)
    if ns.holdout:
        run_holdout(args)
    payload = json.loads(Path(ns.out).read_text(encoding="utf-8"))
    for key, k in fit(payload["cells"]).items():
        print(f"{key}: a={k.a:.4f} b={k.b:.4f} c={k.c:.4f} e={k.e:.4f}")
    print(fit_table(payload["cells"])[1])
    if payload.get("holdout"):
        print("\nheld out (shapes outside the library, other seeds):")
        print(fit_table(payload["holdout"])[1])


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    main()
