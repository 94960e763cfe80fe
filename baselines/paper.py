"""Section 5 of the paper, reproduced: six simulations, their metrics, figures and table.

The closed loop is :func:`simulate`: every step it finds the two nearest neighbours
(:func:`formation_env.neighbors.two_nearest`), calls the controller
(:func:`formation_env.control.controller_step`) and integrates the dynamics
(:mod:`formation_env.dynamics`), all batched over ``(B, N)``; the only Python loop is over
time. :mod:`formation_env.baselines.basin` reuses it.

The six scenarios (:data:`SCENARIOS`) follow the paper's Figs. 5-10: one robot from
(2.5, −2) onto the 7-harmonic star, five robots onto the ellipse, six onto the star, as
point particles and as unicycles. The paper does not give the groups' starts; ours are a
random cluster (seeded) of radius 0.25 around the paper's single-robot start, with
headings drawn uniformly for unicycles. :func:`evaluate` measures what the acceptance
asks for; :func:`run_paper` writes figures and the results table.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_env.control import ControllerParams, controller_step, init_controller_state
from formation_env.control.coordination import chain_springs
from formation_env.dynamics import DEFAULT_DT, point_step, unicycle_step
from formation_env.neighbors import two_nearest
from formation_env.task.success import CHAIN_TOLERANCE, CURVE_TOLERANCE, MIN_PAIR_DISTANCE

__all__ = [
    "Scenario",
    "SCENARIOS",
    "SimResult",
    "simulate",
    "initial_state",
    "scenario_metrics",
    "run_scenario",
    "run_paper",
    "results_markdown",
    "plot_scenario",
    "REACH_TIME",
    "RUN_TIME",
    "ABLATIONS",
    "seed_sweep",
    "sweep_markdown",
]

#: every robot must be on the curve by this time (acceptance, seconds)
REACH_TIME: float = 20.0
#: length of an acceptance run (seconds)
RUN_TIME: float = 40.0


@dataclass(frozen=True)
class Scenario:
    """One simulation of section 5.

    Attributes:
        number: 1-6, the row of the issue's table.
        name: short identifier, e.g. ``"star_6_point"``.
        shape: library shape name.
        n_robots: robots in the swarm.
        dynamics: ``"point"`` or ``"unicycle"``.
        figure: the paper's figure number.
        start: centre of the start cluster.
        spread: radius of the start cluster (0 for one robot).
        seed: seed of the start cluster and headings.
        curve_tol: acceptance distance to the curve.
        spring_tol: acceptance mean spring error.
    """

    number: int
    name: str
    shape: str
    n_robots: int
    dynamics: str
    figure: int
    start: tuple[float, float] = (2.5, -2.0)
    spread: float = 0.25
    seed: int = 0
    min_separation: float = 0.08
    heading: str = "random"
    curve_tol: float = CURVE_TOLERANCE["point"]
    spring_tol: float = CHAIN_TOLERANCE["point"]


#: the unicycle scenarios' acceptance (the v1 tasks' success tolerances, which are these)
_UNICYCLE_TOL = {
    "curve_tol": CURVE_TOLERANCE["unicycle"],
    "spring_tol": CHAIN_TOLERANCE["unicycle"],
}


SCENARIOS: tuple[Scenario, ...] = (
    Scenario(1, "single_point", "star", 1, "point", 5),
    Scenario(2, "ellipse_5_point", "ellipse", 5, "point", 6),
    Scenario(3, "star_6_point", "star", 6, "point", 7),
    Scenario(4, "single_unicycle", "star", 1, "unicycle", 8, **_UNICYCLE_TOL),
    Scenario(5, "ellipse_5_unicycle", "ellipse", 5, "unicycle", 9, **_UNICYCLE_TOL),
    Scenario(6, "star_6_unicycle", "star", 6, "unicycle", 10, **_UNICYCLE_TOL),
)


@dataclass
class SimResult:
    """Trajectories of a closed-loop run.

    Attributes:
        times: ``(T + 1,)`` seconds.
        poses: ``(T + 1, B, N, 3)`` (heading 0 for points).
        commands: ``(T, B, N, 2)`` the commands applied (before the dynamics' clipping).
        in_phase2: ``(T + 1, B, N)`` phase flags.
        fallback: ``(T + 1, B, N)`` robust-mode latches.
        dynamics: ``"point"`` or ``"unicycle"``.
        d_des: the spring length used.
        refs: ``(T + 1, B, N, 2)`` virtual reference particles (unicycles).
    """

    times: NDArray[np.float64]
    poses: NDArray[np.float64]
    commands: NDArray[np.float64]
    in_phase2: NDArray[np.bool_]
    fallback: NDArray[np.bool_]
    dynamics: str
    d_des: float
    refs: NDArray[np.float64]

    @property
    def positions(self) -> NDArray[np.float64]:
        """``(T + 1, B, N, 2)``."""
        return self.poses[..., :2]


def simulate(
    shape: Any,
    params: ControllerParams,
    init: ArrayLike,
    t_end: float = RUN_TIME,
    dt: float = DEFAULT_DT,
    sensing_radius: float = math.inf,
    progress: bool = False,
    stop_when: Any | None = None,
) -> SimResult:
    """Run the closed loop: neighbours → controller → dynamics, batched over (B, N).

    Args:
        shape: the formation shape.
        params: controller parameters.
        init: ``(B, N, 2)`` positions (point robots) or ``(B, N, 3)`` poses (unicycles).
        t_end: simulated seconds.
        dt: control period.
        sensing_radius: range of the neighbour sensor (the controller applies its own
            spring cut-off on top).
        progress: show a tqdm bar.
        stop_when: optional callable ``(step, poses (B, N, 3), state) -> bool``; the run
            stops early (arrays are truncated) when it returns True.

    Returns:
        A :class:`SimResult`.
    """
    x0 = np.asarray(init, dtype=np.float64)
    if x0.ndim != 3 or x0.shape[-1] not in (2, 3):
        raise ValueError(f"init must be (B, N, 2) or (B, N, 3), got {x0.shape}")
    if not math.isfinite(t_end) or t_end <= 0:
        raise ValueError(f"t_end must be positive, got {t_end!r}")
    dynamics = "unicycle" if x0.shape[-1] == 3 else "point"
    B, N = x0.shape[:2]
    n_steps = int(round(t_end / dt))
    state = init_controller_state(x0, params, shape)
    poses = np.zeros((n_steps + 1, B, N, 3))
    poses[0, ..., : x0.shape[-1]] = x0
    refs = np.zeros((n_steps + 1, B, N, 2))
    refs[0] = x0[..., :2]
    commands = np.zeros((n_steps, B, N, 2))
    phase2 = np.zeros((n_steps + 1, B, N), dtype=bool)
    fallback = np.zeros((n_steps + 1, B, N), dtype=bool)
    steps = range(n_steps)
    if progress:
        from formation_env._progress import progress_bar

        steps = progress_bar(steps, desc="simulate", unit="step", leave=False)
    cur = x0.copy()
    last = n_steps
    for k in steps:
        nb = two_nearest(cur[..., :2], sensing_radius)
        state, cmd = controller_step(shape, params, state, cur, nb.rel, nb.mask, dt, dynamics)
        if dynamics == "point":
            cur = point_step(cur, cmd, dt, params.v_max)
        else:
            cur = unicycle_step(cur, cmd, dt, params.v_max, params.w_max)
        commands[k] = cmd
        poses[k + 1, ..., : cur.shape[-1]] = cur
        refs[k + 1] = state.ref_pos
        phase2[k + 1] = state.in_phase2
        fallback[k + 1] = state.fallback
        if stop_when is not None and stop_when(k + 1, poses[k + 1], state):
            last = k + 1
            break
    return SimResult(
        times=np.arange(last + 1) * dt,
        poses=poses[: last + 1],
        commands=commands[:last],
        in_phase2=phase2[: last + 1],
        fallback=fallback[: last + 1],
        dynamics=dynamics,
        d_des=state.d_des,
        refs=refs[: last + 1],
    )


def initial_state(scenario: Scenario, rng: np.random.Generator) -> NDArray[np.float64]:
    """Start positions ``(1, N, 2)`` or poses ``(1, N, 3)`` of a scenario.

    One robot starts exactly at ``scenario.start``. A group starts as a uniform random
    cluster in the disc of radius ``spread`` around it, redrawn until no two robots are
    closer than 0.08 (so the start itself respects the 0.03 clearance with margin).
    Unicycle headings are uniform in (−π, π].
    """
    n = scenario.n_robots
    c = np.asarray(scenario.start, dtype=np.float64)
    if n == 1:
        pos = c[None, :]
    else:
        for _ in range(10_000):
            r = scenario.spread * np.sqrt(rng.uniform(size=n))
            a = rng.uniform(-np.pi, np.pi, size=n)
            pos = c + np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
            d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(n) * 1e9
            if d.min() >= scenario.min_separation:
                break
        else:  # the disc is large enough for the scenarios
            raise ValueError("could not draw a start cluster; increase the spread")
    if scenario.dynamics == "unicycle":
        if scenario.heading == "random":
            heading = rng.uniform(-np.pi, np.pi, size=(n, 1))
        else:  # facing the origin (the shapes' centre)
            heading = np.arctan2(-pos[:, 1:2], -pos[:, 0:1])
        return np.concatenate([pos, heading], axis=-1)[None]
    return pos[None]


def _first_time_all_within(
    dist: NDArray[np.float64], times: NDArray[np.float64], tol: float
) -> float:
    """First time after which every robot stays within ``tol`` (inf if never)."""
    bad = (dist > tol).any(axis=-1)  # (T,)
    if bad[-1]:
        return math.inf
    idx = np.nonzero(bad)[0]
    return float(times[0] if idx.size == 0 else times[min(idx[-1] + 1, len(times) - 1)])


def scenario_metrics(
    result: SimResult,
    shape: Any,
    params: ControllerParams,
    curve_tol: float,
    spring_tol: float,
    reach_time: float = REACH_TIME,
) -> dict[str, Any]:
    """Acceptance metrics of one run (swarm 0).

    Metrics:
        ``max_final_distance``: the largest distance of any robot to the curve over
        ``[reach_time, end]`` (acceptance: ≤ ``curve_tol``). ``settle_time``: from when
        on every robot stays within ``curve_tol``. ``chain_spring_error``: mean ``|d − d_des|``
        over ``[reach_time, end]`` and over the springs that act on the curve: of the two
        nearest neighbours within the cut-off ``sensing_factor · d_des``, the nearest
        ahead and the nearest behind along the tangent
        (:func:`~formation_env.control.coordination.chain_springs`). ``neighbour_spring_error``:
        the same over both nearest neighbours, which for an open chain of N robots at
        exactly ``d_des`` is ``d_des / N`` (the two end robots' second neighbours sit at
        ``2 d_des``; docs/paper.md). ``connected``: the acting springs link all robots at
        every sample of the window, so a small spring error is not bought by drifting
        apart.
        ``min_pair_distance`` over the whole run; ``nan_free``; ``within_limits`` (the
        commands respect the actuator limits).
    """
    times = result.times
    pos = result.positions[:, 0]  # (T+1, N, 2)
    n = pos.shape[1]
    _, dist = shape.closest(pos)  # (T+1, N)
    window = times >= reach_time - 1e-9
    max_final = float(dist[window].max()) if window.any() else math.inf
    settle = _first_time_all_within(dist, times, curve_tol)
    cutoff = params.sensing_factor * result.d_des
    spring, spring_all, connected = 0.0, 0.0, True
    if n >= 2 and window.any():
        wpos = pos[window]  # (W, N, 2): the window's samples, batched like swarms
        nb = two_nearest(wpos)
        active = nb.mask & (nb.dist <= cutoff)  # (W, N, 2)
        theta, _ = shape.closest(wpos)  # (W, N)
        tangent = shape.efd_derivative(theta, 1)
        t_hat = tangent / np.linalg.norm(tangent, axis=-1, keepdims=True)
        acting, _ = chain_springs(nb.rel, active, t_hat)
        err = np.abs(nb.dist - result.d_des)
        spring = float(err[acting].mean()) if acting.any() else 0.0
        spring_all = float(err[nb.mask].mean())
        connected = all(_connected(nb.index[w], acting[w]) for w in range(wpos.shape[0]))
    if n >= 2:
        diff = pos[:, :, None, :] - pos[:, None, :, :]
        pd = np.linalg.norm(diff, axis=-1) + np.eye(n) * 1e9
        min_pair = float(pd.min())
    else:
        min_pair = math.inf
    cmds = result.commands
    nan_free = bool(np.all(np.isfinite(result.poses)) and np.all(np.isfinite(cmds)))
    tol = 1e-9
    if result.dynamics == "point":
        within = bool(np.all(np.linalg.norm(cmds, axis=-1) <= params.v_max * (1 + tol)))
    else:
        within = bool(
            np.all(np.abs(cmds[..., 0]) <= params.v_max * (1 + tol))
            and np.all(np.abs(cmds[..., 1]) <= params.w_max * (1 + tol))
        )
    passed = (
        max_final <= curve_tol
        and spring <= spring_tol
        and connected
        and min_pair >= MIN_PAIR_DISTANCE
        and nan_free
        and within
    )
    return {
        "max_final_distance": max_final,
        "settle_time": settle,
        "chain_spring_error": spring,
        "neighbour_spring_error": spring_all,
        "connected": bool(connected),
        "min_pair_distance": min_pair,
        "nan_free": nan_free,
        "within_limits": within,
        "fallback_fraction": float(result.fallback[-1].mean()),
        "passed": bool(passed),
    }


def _connected(index: NDArray[np.int64], active: NDArray[np.bool_]) -> bool:
    """Whether the undirected graph of active springs ``(N, 2)`` connects all N robots."""
    n = index.shape[0]
    if n <= 1:
        return True
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows = np.repeat(np.arange(n), 2)[active.ravel()]
    cols = index.ravel()[active.ravel()]
    g = coo_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
    ncomp, _ = connected_components(g, directed=False)
    return bool(ncomp == 1)


def run_scenario(
    scenario: Scenario,
    params: ControllerParams | None = None,
    t_end: float = RUN_TIME,
    dt: float = DEFAULT_DT,
    progress: bool = False,
) -> tuple[dict[str, Any], SimResult, Any]:
    """Simulate one scenario and evaluate it.

    Returns:
        ``(record, result, shape)``; the record holds the scenario's description and the
        metrics of :func:`evaluate`.
    """
    from formation_env.shapes import get_shape

    params = ControllerParams() if params is None else params
    shape = get_shape(scenario.shape)
    rng = np.random.default_rng(scenario.seed)
    init = initial_state(scenario, rng)
    result = simulate(shape, params, init, t_end, dt, progress=progress)
    metrics = scenario_metrics(result, shape, params, scenario.curve_tol, scenario.spring_tol)
    record: dict[str, Any] = {
        "scenario": scenario.number,
        "name": scenario.name,
        "shape": scenario.shape,
        "dynamics": scenario.dynamics,
        "n_robots": scenario.n_robots,
        "figure": scenario.figure,
        "curve_tol": scenario.curve_tol,
        "spring_tol": scenario.spring_tol,
        "d_des": result.d_des,
        "phase1_law": params.phase1_law,
        "phase2_coupling": params.phase2_coupling,
        **metrics,
    }
    return record, result, shape


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    return x


def results_markdown(records: list[dict[str, Any]]) -> str:
    """The results table in markdown."""
    head = (
        "| # | scenario | dynamics | N | max dist t≥20 s | settle (s) | spring err | "
        "spring err (all 2-NN) | min pair | passed |\n"
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
    )

    def f(v: Any, fmt: str) -> str:
        return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt % v

    rows = [
        f"| {r['scenario']} | {r['name']} (Fig. {r['figure']}) | {r['dynamics']} | "
        f"{r['n_robots']} | {f(r['max_final_distance'], '%.4f')} (≤ {r['curve_tol']}) | "
        f"{f(r['settle_time'], '%.2f')} | {f(r['chain_spring_error'], '%.4f')} "
        f"(≤ {r['spring_tol']}) | {f(r['neighbour_spring_error'], '%.4f')} | "
        f"{f(r['min_pair_distance'], '%.3f')} | {'yes' if r['passed'] else 'NO'} |"
        for r in records
    ]
    return head + "\n".join(rows) + "\n"


def plot_scenario(
    result: SimResult,
    shape: Any,
    title: str,
    path: str,
    snapshots: tuple[float, ...] = (0.0, 2.0, 5.0, 10.0, 20.0, 40.0),
) -> None:
    """Trajectories with snapshots at several times, as in the paper's Figs. 5-10.

    Args:
        result: the run.
        shape: its shape (the curve is drawn from the EFD).
        title: figure title.
        path: output png.
        snapshots: times at which robots (and their active springs) are drawn.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos = result.positions[:, 0]  # (T+1, N, 2)
    n = pos.shape[1]
    curve = shape.sample(512)
    curve = np.vstack([curve, curve[:1]])
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    ax.plot(curve[:, 0], curve[:, 1], "k--", lw=1.0, label="desired curve")
    colors = plt.cm.tab10(np.arange(n) % 10)
    for i in range(n):  # drawing only: one line per robot
        ax.plot(pos[:, i, 0], pos[:, i, 1], "-", color=colors[i], lw=0.9, alpha=0.8)
    cmap = plt.cm.viridis
    t_max = result.times[-1]
    for j, t in enumerate(snapshots):
        if t > t_max + 1e-9:
            continue
        k = int(np.argmin(np.abs(result.times - t)))
        c = cmap(j / max(len(snapshots) - 1, 1))
        p = pos[k]
        if result.dynamics == "unicycle":
            th = result.poses[k, 0, :, 2]
            ax.quiver(p[:, 0], p[:, 1], np.cos(th), np.sin(th), color=c, scale=25, width=0.006)
        ax.scatter(p[:, 0], p[:, 1], s=22, color=c, zorder=3, label=f"t = {t:g} s")
        if n >= 2:
            nb = two_nearest(p[None])
            act = nb.mask[0] & (nb.dist[0] <= 1.5 * result.d_des + 1e-12)
            for s in range(2):
                sel = act[:, s]
                q = p[nb.index[0, :, s]]
                segs_x = np.stack([p[sel, 0], q[sel, 0]])
                segs_y = np.stack([p[sel, 1], q[sel, 1]])
                ax.plot(segs_x, segs_y, "-", color=c, lw=0.6, alpha=0.7)
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_paper(
    out_dir: str = os.path.join("docs", "figures"),
    params: ControllerParams | None = None,
    scenarios: tuple[Scenario, ...] = SCENARIOS,
    figures: bool = True,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Run the six simulations, write figures and the results table (markdown and JSON).

    Args:
        out_dir: where ``paper_*.png``, ``paper_results.md`` and ``paper_results.json`` go.
        params: controller parameters (paper defaults if None).
        scenarios: which scenarios.
        figures: draw the figures.
        progress: tqdm bar over scenarios.

    Returns:
        One record per scenario (see :func:`run_scenario`).
    """
    params = ControllerParams() if params is None else params
    os.makedirs(out_dir, exist_ok=True)
    records = []
    it: Any = scenarios
    if progress:
        from formation_env._progress import progress_bar

        it = progress_bar(scenarios, desc="paper scenarios", unit="run")
    for sc in it:
        rec, res, shape = run_scenario(sc, params)
        if figures:
            fname = f"paper_{sc.number}_{sc.name}.png"
            plot_scenario(
                res,
                shape,
                f"#{sc.number}: {sc.n_robots} {sc.dynamics} robot(s), {sc.shape} "
                f"(paper Fig. {sc.figure})",
                os.path.join(out_dir, fname),
            )
            rec["figure_file"] = fname
        records.append(_json_safe(rec))
    with open(os.path.join(out_dir, "paper_results.md"), "w", encoding="utf-8") as fh:
        fh.write(results_markdown(records))
    with open(os.path.join(out_dir, "paper_results.json"), "w", encoding="utf-8") as fh:
        json.dump({"params": asdict(params), "records": records}, fh, indent=2)
    return records


def _ablations() -> dict[str, ControllerParams]:
    base = ControllerParams()
    return {
        "our defaults": base,
        "printed law": ControllerParams.printed(),
        "additive phase 2": base.replace(phase2_coupling="additive"),
        "linear spring": base.replace(spring_model="linear"),
        "cut-off 1.5 d_des": base.replace(sensing_factor=1.5),
        "raw-reference tracking": base.replace(track_reference="raw"),
        "no reference governor": base.replace(governor=False),
        "no separation monitor": base.replace(safety_distance=0.0),
        "phi rate = omega in the EFD parameter": base.replace(phase2_clock="parameter"),
        "omega = 0.25": base.replace(omega=0.25),
    }


#: named configurations of the closing note: our defaults with one change removed each
ABLATIONS: dict[str, ControllerParams] = _ablations()


def seed_sweep(
    params: ControllerParams,
    n_seeds: int = 24,
    scenarios: tuple[Scenario, ...] = SCENARIOS,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Run every scenario from ``n_seeds`` start clusters (seeds 0..n-1; one run for N = 1).

    Returns:
        One record per scenario: ``passed`` / ``runs`` and the worst ``max_final_distance``,
        ``chain_spring_error`` and ``min_pair_distance`` over the runs, and whether all runs
        stayed ``connected``.
    """
    from dataclasses import replace as _replace

    out = []
    it: Any = scenarios
    if progress:
        from formation_env._progress import progress_bar

        it = progress_bar(scenarios, desc="seed sweep", unit="scenario", leave=False)
    for sc in it:
        seeds = [sc.seed] if sc.n_robots == 1 else list(range(n_seeds))
        recs = [run_scenario(_replace(sc, seed=s), params)[0] for s in seeds]
        out.append(
            {
                "scenario": sc.number,
                "name": sc.name,
                "passed": int(sum(r["passed"] for r in recs)),
                "runs": len(recs),
                "worst_max_final_distance": max(r["max_final_distance"] for r in recs),
                "worst_chain_spring_error": max(r["chain_spring_error"] for r in recs),
                "worst_min_pair_distance": min(r["min_pair_distance"] for r in recs),
                "all_connected": all(r["connected"] for r in recs),
            }
        )
    return out


def sweep_markdown(sweeps: dict[str, list[dict[str, Any]]]) -> str:
    """Markdown table of named seed sweeps (one row per configuration)."""
    first = next(iter(sweeps.values()))
    head = "| configuration | " + " | ".join(f"#{r['scenario']}" for r in first) + " |\n"
    head += "| --- |" + " --- |" * len(first) + "\n"
    rows = []
    for name, recs in sweeps.items():
        cells = []
        for r in recs:
            mp = r["worst_min_pair_distance"]
            mp_s = "—" if mp is None or not math.isfinite(mp) else f"{mp:.3f}"
            split = "" if r["all_connected"] else ", split"
            cells.append(
                f"{r['passed']}/{r['runs']}: {r['worst_max_final_distance']:.3f} / "
                f"{r['worst_chain_spring_error']:.3f} / {mp_s}{split}"
            )
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return head + "\n".join(rows) + "\n"
