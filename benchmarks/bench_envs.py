"""Environment throughput, side by side with MPE2 and VMAS in the same run.

Run: ``python -m benchmarks.bench_envs`` (or ``formation-env bench``; ``--quick`` for a
short run, ``--json`` for machine-readable output, ``--plot PATH`` for the scaling plot).

Why side by side: the machine this package is developed on has 2 cores shared with other
jobs, so absolute figures move by 2× from minute to minute. Every peer is therefore timed
in the same process, interleaved with ours in rounds (ours, peer, ours, peer, ...), and
the table reports medians over rounds and the *ratio*, which is what the targets are.

Cases
    1. PettingZoo Parallel API, one swarm of N = 6 unicycles on the degree-14 star, random
       actions, vs ``mpe2.simple_spread_v3`` (``simple_spread_v4`` on mpe2 1.2;
       continuous actions, N = 6).
    2. The native vector env, agent-steps/s at (B, N) = (4096, 5) and (1024, 50), vs a
       VMAS swarm of ``DiffDrive`` agents observing their two nearest neighbours (a small
       scenario written here on VMAS's public API; no collisions, CPU).
    3. Scaling: one swarm of N = 10 … 10,000 through the vector env (and the PettingZoo
       figure beside it), the ratio t(10,000)/t(1,000) and the peak RSS of a process that
       runs only our N = 10,000 swarm.
    4. The IP kernel (F and ∇F at degree 14), from ``benchmarks.bench_shapes``.
    5. The v1 and dynamic tasks, ours only, each timed in the same rounds as its v0
       reference: the vector env at (4096, 5) on ``Formation-v1`` (even spacing on the
       star, the v1 rewards) beside case 2's v0 env, and the PettingZoo ``Star6-v1``,
       ``Moving-v1`` and ``RandomShape-v1`` beside case 1's v0 env. Reported as the cost
       ratio v1/v0 and as ratios to ``Star6-v1``: what the spacing, the moving target and
       the random shapes add to a step.

For a regression against another git revision, see ``benchmarks.bench_compare``
(``formation-env bench --compare REV``).

Peers are optional (``pip install formation_env[bench]``): a missing one is skipped with
a note. No peer code is copied here.
"""

from __future__ import annotations

import argparse
import gc
import json
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["run_benchmark", "format_table", "plot_scaling", "main"]

Step = Callable[[], None]

#: steps of one timed round of the vector-env cases (see run_benchmark)
VECTOR_ROUND_STEPS = 30
#: untimed steps before each of those rounds, for both sides (see run_benchmark)
VECTOR_ROUND_WARMUP = 10
#: the v1 task of the vector-env case at (4096, 5), on the v0 case's star and N
VECTOR_V1_TASK = "formation_v1"
#: the PettingZoo v1 tasks of case 5, the first one the reference of the others' ratios
PARALLEL_V1_TASKS = ("Star6-v1", "Moving-v1", "RandomShape-v1")


# ---------------------------------------------------------------------- timing helpers
def _cycling(step_fn: Callable[[Any], Any], actions: list[Any]) -> Step:
    """A step function that feeds ``step_fn`` the pre-drawn ``actions`` in turn (drawing
    them inside the timed loop would time the random generator)."""
    k = [0]

    def step() -> None:
        step_fn(actions[k[0] % len(actions)])
        k[0] += 1

    return step


def _interleaved(
    makers: dict[str, Callable[[], Step]], rounds: int, steps: int
) -> dict[str, float]:
    """Median seconds per step of each maker's step function, timed in alternating rounds."""
    fns = {name: make() for name, make in makers.items()}
    for fn in fns.values():  # warm-up: compilation, caches, first allocations
        for _ in range(max(2, steps // 5)):
            fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            times[name].append(_timed(fn, steps))
    return {name: float(np.median(v)) for name, v in times.items()}


def _timed(fn: Step, steps: int, warmup: int = 1) -> float:
    """Seconds per step of ``steps`` calls, after ``warmup`` untimed calls, with the
    garbage collector paused (as ``timeit`` does). Why: rounds alternate between sides,
    and one side's garbage (a 10,000-agent dict per PettingZoo step) must not be
    collected, or its caches refilled, on the other side's clock."""
    for _ in range(warmup):
        fn()
    enabled = gc.isenabled()
    gc.disable()
    try:
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        return (time.perf_counter() - t0) / steps
    finally:
        if enabled:
            gc.enable()


def _set_threads(side: str, n: int) -> None:
    """Threads of one side: numba's pool for ours, torch's intra-op pool for VMAS."""
    if side == "vmas":
        import torch

        torch.set_num_threads(n)
    else:
        import numba

        numba.set_num_threads(n)


def _best_threads(side: str, fn: Step, steps: int) -> int:
    """1 or all cores, whichever is faster right now. On a shared, loaded machine a
    spinning OpenMP pool can be 50x slower than one thread (torch.sin on 4096 floats took
    7 ms here), so each side gets its own best setting rather than a fixed one."""
    import os

    ncpu = os.cpu_count() or 1
    if ncpu == 1:
        return 1
    best, best_t = 1, float("inf")
    for n in (1, ncpu, 1, ncpu):
        _set_threads(side, n)
        fn()
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        dt = time.perf_counter() - t0
        if dt < best_t:
            best, best_t = n, dt
    _set_threads(side, best)
    return best


def _have(module: str) -> bool:
    try:
        __import__(module)
    except Exception:  # any import failure means "skip this peer"
        return False
    return True


# ---------------------------------------------------------------------- ours
def _ours_parallel(n: int, seed: int = 0, **kw: Any) -> Step:
    import formation_env

    env = formation_env.parallel_env(shape="star", n_robots=n, max_cycles=10**9, **kw)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    acts = [
        {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents}
        for _ in range(64)
    ]
    return _cycling(env.step, acts)


def _large_kwargs(n: int) -> dict[str, Any]:
    """Spawn settings that fit n robots (the default box holds a few thousand)."""
    if n <= 1000:
        return {}
    return {"robot_radius": 0.01, "spawn": ((-3.5, -3.5), (3.5, 3.5))}


def _ours_vector(b: int, n: int, seed: int = 0, **kw: Any) -> Step:
    from formation_env.envs.vector_env import FormationVectorEnv

    env = FormationVectorEnv(num_envs=b, shape="star", n_robots=n, max_cycles=10**9, **kw)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    acts = [rng.uniform(-1, 1, (b, 2 * n)).astype(np.float32) for _ in range(4)]
    return _cycling(env.step, acts)


def _ours_task_parallel(task: str, seed: int = 0) -> Step:
    """A PettingZoo step on a registered task, reset whenever its episode ends.

    Why the task's own episode length, not ``max_cycles=10**9`` as the v0 cases: a task
    with a schedule (``Moving-v1``) checks its shapes against the smallest scale of every
    step of the episode when it is built, which a billion steps would take hours to do.
    The reset every 1200 steps is part of the task's cost, as it is in training.
    """
    import formation_env

    env = formation_env.parallel_env(task=task)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    acts = [
        {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents}
        for _ in range(64)
    ]

    def step(actions: dict[str, Any]) -> None:
        if not env.agents:
            env.reset()
        env.step(actions)

    return _cycling(step, acts)


# ---------------------------------------------------------------------- peers
def _mpe2_spread() -> Any:
    """mpe2's simple-spread module: ``simple_spread_v3`` (mpe2 <= 1.1, the documented
    figures) or ``simple_spread_v4`` (mpe2 1.2 ships only that one, same arguments)."""
    try:
        from mpe2 import simple_spread_v3 as spread
    except ImportError:
        from mpe2 import simple_spread_v4 as spread
    return spread


def _mpe2_parallel(n: int, seed: int = 0) -> Step:
    env = _mpe2_spread().parallel_env(N=n, continuous_actions=True, max_cycles=10**9)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    acts = [
        {a: rng.uniform(0, 1, env.action_space(a).shape).astype(np.float32) for a in env.agents}
        for _ in range(64)
    ]
    return _cycling(env.step, acts)


def _vmas_scenario() -> Any:
    """A VMAS scenario: N DiffDrive agents, observation = own state + 2 nearest neighbours."""
    import torch
    from vmas.simulator.core import Agent, World
    from vmas.simulator.dynamics.diff_drive import DiffDrive
    from vmas.simulator.scenario import BaseScenario

    class Swarm2NN(BaseScenario):
        def make_world(self, batch_dim: int, device: torch.device, **kwargs: Any) -> World:
            self.n = int(kwargs.get("n_agents", 5))
            world = World(batch_dim, device, dt=0.05)
            for i in range(self.n):
                world.add_agent(Agent(name=f"agent_{i}", collide=False, dynamics=DiffDrive(world)))
            self._nb: torch.Tensor | None = None
            return world

        def reset_world_at(self, env_index: int | None = None) -> None:
            for agent in self.world.agents:
                shape = (1, 2) if env_index is not None else (self.world.batch_dim, 2)
                pos = torch.empty(shape, device=self.world.device).uniform_(-2.5, 2.5)
                agent.set_pos(pos.squeeze(0) if env_index is not None else pos, env_index)

        def observation(self, agent: Any) -> torch.Tensor:
            agents = self.world.agents
            if agent is agents[0]:  # one pairwise pass per step, shared by all agents
                pos = torch.stack([a.state.pos for a in agents], dim=1)  # (B, N, 2)
                d = torch.cdist(pos, pos)
                d.diagonal(dim1=1, dim2=2).fill_(float("inf"))
                idx = d.topk(2, dim=-1, largest=False).indices  # (B, N, 2)
                nb = torch.gather(
                    pos.unsqueeze(1).expand(-1, pos.shape[1], -1, -1),
                    2,
                    idx.unsqueeze(-1).expand(-1, -1, -1, 2),
                )  # (B, N, 2, 2)
                self._nb = (nb - pos.unsqueeze(2)).flatten(2)  # (B, N, 4)
            i = agents.index(agent)
            assert self._nb is not None
            return torch.cat(
                [agent.state.pos, agent.state.vel, agent.state.rot, self._nb[:, i]], dim=-1
            )

        def reward(self, agent: Any) -> torch.Tensor:
            return -torch.linalg.vector_norm(agent.state.pos, dim=-1)

    return Swarm2NN()


def _vmas_vector(b: int, n: int, seed: int = 0) -> Step:
    import torch
    import vmas

    env = vmas.make_env(
        scenario=_vmas_scenario(), num_envs=b, device="cpu", continuous_actions=True,
        seed=seed, n_agents=n,
    )  # fmt: skip
    env.reset()
    gen = torch.Generator().manual_seed(seed)
    acts = [[torch.rand((b, 2), generator=gen) * 2 - 1 for _ in range(n)] for _ in range(4)]

    def step_no_grad(actions: Any) -> None:
        with torch.no_grad():
            env.step(actions)

    return _cycling(step_no_grad, acts)


# ---------------------------------------------------------------------- RSS child
_PEAK = """
def _peak_kb():
    # VmHWM: the peak RSS of this process's own address space. Not ru_maxrss: on Linux
    # that keeps the parent's high-water mark across fork/exec, so a child started from a
    # benchmark that holds torch and VMAS reported the parent's ~600 MB whatever it ran
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
"""

_RSS_CHILD = (
    _PEAK
    + """
import sys
sys.path[:0] = {path!r}
import numba
numba.set_num_threads({threads})
from benchmarks.bench_envs import _ours_vector, _large_kwargs
n = {n}
step = _ours_vector(1, n, **_large_kwargs(n))
for _ in range({steps}):
    step()
print(_peak_kb())
"""
)

_IMPORT_CHILD = (
    _PEAK
    + """
import formation_env
print(_peak_kb())
"""
)


def _child_rss_mb(n: int | None, steps: int = 0, threads: int = 1) -> float | None:
    """Peak RSS (MB) of a fresh process that builds our N = n swarm and steps it; with
    ``n=None``, of a bare ``import formation_env`` (the reference the figure sits on).

    The child imports only the benchmark module (numpy at its top) and the env: no torch,
    VMAS, MPE2 or matplotlib. It runs at ``threads`` numba threads, the count the scaling
    rows were timed at, so it runs the kernel the parent has just compiled and cached
    (serial or parallel). A kernel compiled in the child instead adds the compiler's
    memory: about 290-300 MB peak for this child, against about 190 MB from the cache.
    """
    code = (
        _IMPORT_CHILD
        if n is None
        else _RSS_CHILD.format(path=list(sys.path), n=n, steps=steps, threads=threads)
    )
    try:
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=600
        )
        return int(out.stdout.strip().splitlines()[-1]) / 1024.0
    except (subprocess.SubprocessError, ValueError, IndexError):
        return None


# ---------------------------------------------------------------------- driver
def run_benchmark(quick: bool = False) -> dict[str, Any]:
    """Measure every case; returns a dict (the table is :func:`format_table`)."""
    import numba
    import torch
    from tqdm.auto import tqdm

    ncpu = numba.config.NUMBA_NUM_THREADS
    del torch  # imported early so that its thread pool exists before ours is probed
    rounds = 3 if quick else 7
    notes: list[str] = []
    res: dict[str, Any] = {"notes": notes}
    # one tick per case: PettingZoo, two vector sizes, thread probe, four scaling sizes,
    # the RSS children, the IP kernel
    bar = tqdm(total=10, desc="bench", unit="case", leave=False)

    # 1. PettingZoo parallel, N = 6
    # (and 5, the PettingZoo v1 tasks, in the same rounds)
    makers: dict[str, Callable[[], Step]] = {"ours": lambda: _ours_parallel(6)}
    if _have("mpe2"):
        makers["mpe2"] = lambda: _mpe2_parallel(6)
    else:
        notes.append("mpe2 not installed: case 1 has no peer (pip install mpe2)")
    for task in PARALLEL_V1_TASKS:
        makers[task] = lambda task=task: _ours_task_parallel(task)
    t = _interleaved(makers, rounds, 100 if quick else 400)
    res["parallel6"] = {k: 1.0 / t[k] for k in ("ours", "mpe2") if k in t}  # env-steps/s
    res["parallel_v1"] = {task: 1.0 / t[task] for task in PARALLEL_V1_TASKS}
    bar.update()

    # 2. vector env vs VMAS
    have_vmas = _have("vmas")
    if not have_vmas:
        notes.append("vmas not installed: case 2 has no peer (pip install vmas)")
    res["vector"] = []
    for b, n in ((4096, 5), (1024, 50)):
        makers = {"ours": lambda b=b, n=n: _ours_vector(b, n)}
        if have_vmas:
            makers["vmas"] = lambda b=b, n=n: _vmas_vector(b, n)
        if (b, n) == (4096, 5):  # case 5: the v1 task in the same rounds
            makers["ours_v1"] = lambda b=b, n=n: _ours_vector(b, n, task=VECTOR_V1_TASK)
        fns = {k: m() for k, m in makers.items()}
        threads = {k: _best_threads(k, fn, 2) for k, fn in fns.items()}
        # each side at its own best thread count, alternating sides round by round, each
        # round after VECTOR_ROUND_WARMUP untimed steps. Why: after a switch the first
        # steps are slow for ~10 steps (ours after a one-thread VMAS round: 4.9 ms for
        # the first, 3.5 for the third, 2.9 from the tenth on; alone, 2.9 throughout):
        # the other side's OpenMP threads still spin, and an idle core is woken. That
        # transient belongs to the alternation, not to either simulator
        t: dict[str, list[float]] = {k: [] for k in fns}
        steps = 5 if quick else VECTOR_ROUND_STEPS
        warmup = 1 if quick else VECTOR_ROUND_WARMUP
        for _ in range(rounds):
            for k, fn in fns.items():
                _set_threads(k, threads[k])
                t[k].append(_timed(fn, steps, warmup))
        del fns
        rates = {k: b * n / float(np.median(v)) for k, v in t.items()}
        row = {"B": b, "N": n, **{k: v for k, v in rates.items() if k != "ours_v1"}}
        row["threads"] = {k: v for k, v in threads.items() if k != "ours_v1"}
        res["vector"].append(row)
        if "ours_v1" in rates:
            res["vector_v1"] = {
                "B": b, "N": n, "task": VECTOR_V1_TASK, "v0": rates["ours"],
                "v1": rates["ours_v1"], "threads": threads["ours_v1"],
            }  # fmt: skip
        bar.update()
    _set_threads("ours", ncpu)

    # 3. scaling, one swarm
    sizes = (10, 100, 1000, 10000)
    res["scaling"] = []
    big = _ours_vector(1, sizes[-1], **_large_kwargs(sizes[-1]))
    res["scaling_threads"] = _best_threads("ours", big, 2 if quick else 5)
    del big
    bar.update()
    for n in sizes:
        # at least 10 (4) steps a round: with 3, one load spike on this shared machine moved
        # t(10,000)/t(1,000) between 10 and 17 from run to run
        steps = max(10, min(200, 20000 // n)) if not quick else max(4, min(50, 5000 // n))
        kw = _large_kwargs(n)
        t = _interleaved(
            {
                "vector": lambda n=n, kw=kw: _ours_vector(1, n, **kw),
                "parallel": lambda n=n, kw=kw: _ours_parallel(n, **kw),
            },
            rounds,
            steps,
        )
        res["scaling"].append({"N": n, "vector_s": t["vector"], "parallel_s": t["parallel"]})
        bar.update()
    by_n = {r["N"]: r for r in res["scaling"]}
    res["ratio_10k_1k"] = by_n[10000]["vector_s"] / by_n[1000]["vector_s"]
    res["rss_mb_10k"] = _child_rss_mb(10000, 20 if quick else 100, res["scaling_threads"])
    res["rss_mb_import"] = _child_rss_mb(None)
    bar.update()

    # 4. IP kernel
    try:
        from benchmarks.bench_shapes import run_benchmark as bench_shapes

        ip = bench_shapes(sizes=(10**4,) if quick else (10**4, 10**5), repeats=3 if quick else 5)
        res["ip"] = {r["points"]: r["fast_per_s"] for r in ip["rows"]}
    except ImportError:
        notes.append("benchmarks.bench_shapes not importable: no IP figure")
        res["ip"] = {}
    bar.update()
    bar.close()
    res["machine"] = _machine()
    return res


def _machine() -> dict[str, Any]:
    import os
    import platform

    import numba

    info: dict[str, Any] = {
        "cpus": os.cpu_count(),
        "numba_threads": numba.get_num_threads(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
    }
    for mod in ("torch", "vmas", "mpe2", "pettingzoo", "gymnasium"):
        try:
            m = __import__(mod)
            info[mod] = getattr(m, "__version__", "?")
        except Exception:  # a broken optional peer is reported as missing
            info[mod] = None
    try:
        info["load_avg_1min"] = os.getloadavg()[0]
    except OSError:
        pass
    return info


def _ratio(a: float | None, b: float | None) -> str:
    return f"{a / b:7.2f}x" if a and b else "      -"


def _cost(ref_rate: float | None, rate: float | None) -> str:
    """The cost of a step relative to a reference's, from the two throughputs."""
    return f"{ref_rate / rate:7.2f}x" if ref_rate and rate else f"{'-':>8s}"


#: width of the table's first column; the table fits 100 columns
_NAME = 55


def format_table(res: dict[str, Any]) -> str:
    """The one table: ours, peers, ratios, scaling, RSS, IP kernel, the v1 tasks.

    Every line fits 100 columns (a terminal, a commit message, a docs code block).
    """
    lines = []
    add = lines.append
    add(f"{'case':<{_NAME}s} {'ours':>12s} {'peer':>12s} {'ratio':>8s} {'target':>8s}")
    p = res["parallel6"]
    add(
        f"{'PettingZoo N=6 star [env-steps/s] vs mpe2':<{_NAME}s} {p['ours']:12,.0f} "
        f"{p.get('mpe2', float('nan')):12,.0f} {_ratio(p['ours'], p.get('mpe2'))} {'>=15x':>8s}"
    )
    for r in res["vector"]:
        th = r.get("threads", {})
        name = f"vector env B={r['B']} N={r['N']} [agent-steps/s] vs VMAS"
        name += f" (thr {th.get('ours', '?')}/{th.get('vmas', '-')})"
        add(
            f"{name:<{_NAME}s} {r['ours']:12,.0f} {r.get('vmas', float('nan')):12,.0f} "
            f"{_ratio(r['ours'], r.get('vmas'))} {'>=1.5x':>8s}"
        )
    add("")
    add(
        f"{'one swarm, N':<14s} {'vector [env-steps/s]':>22s} {'ms/step':>9s} "
        f"{'PettingZoo [env-steps/s]':>26s}"
    )
    for r in res["scaling"]:
        add(
            f"{r['N']:<14,d} {1 / r['vector_s']:22,.1f} {r['vector_s'] * 1e3:9.2f} "
            f"{1 / r['parallel_s']:26,.1f}"
        )
    add(
        f"(numba threads {res.get('scaling_threads', '?')}) "
        f"t(10,000)/t(1,000) = {res['ratio_10k_1k']:.2f} (target <= 12)"
    )
    add(
        "peak RSS of an N=10,000 process = "
        + (f"{res['rss_mb_10k']:.0f} MB" if res["rss_mb_10k"] else "n/a")
        + " (target < 500 MB)"
        + (
            f"; bare `import formation_env` = {res['rss_mb_import']:.0f} MB"
            if res.get("rss_mb_import")
            else ""
        )
    )
    if res["ip"]:
        add(
            "IP kernel, F and grad F at degree 14: "
            + ", ".join(f"{n:,d} pts {v / 1e6:.1f} M/s" for n, v in res["ip"].items())
            + " (target >= 20 M/s)"
        )
    v = res.get("vector_v1")
    pv = res.get("parallel_v1") or {}
    if v or pv:
        add("")
        add(f"{'v1 and dynamic tasks (ours)':<{_NAME}s} {'steps/s':>12s} {'cost per step':>22s}")
    if v:
        name = f"vector env B={v['B']} N={v['N']} Formation-v1 [agent-steps/s]"
        add(
            f"{name:<{_NAME}s} {v['v1']:12,.0f} {_cost(v['v0'], v['v1'])} "
            f"v0 at B={v['B']} N={v['N']}"
        )
    first = next(iter(pv), None)
    for task, rate in pv.items():
        ref, vs = (p.get("ours"), "v0 N=6 star") if task == first else (pv[first], first)
        add(f"{f'PettingZoo {task} [env-steps/s]':<{_NAME}s} {rate:12,.0f} {_cost(ref, rate)} {vs}")
    m = res["machine"]
    add(
        f"machine: {m['cpus']} CPUs, numba threads {m['numba_threads']}, "
        f"1-min load {m.get('load_avg_1min', float('nan')):.1f}; python {m['python']}, "
        f"numpy {m['numpy']}, numba {m['numba']}"
    )
    add(f"         torch {m['torch']}, vmas {m['vmas']}, mpe2 {m['mpe2']}")
    for note in res["notes"]:
        add(f"note: {note}")
    return "\n".join(lines)


def plot_scaling(res: dict[str, Any], path: str) -> None:
    """Log-log plot of step time against N (one swarm), with a linear reference line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([r["N"] for r in res["scaling"]], dtype=float)
    tv = np.array([r["vector_s"] for r in res["scaling"]]) * 1e3
    tp = np.array([r["parallel_s"] for r in res["scaling"]]) * 1e3
    fig, ax = plt.subplots(figsize=(5.0, 3.6))
    ax.loglog(n, tv, "o-", label="native vector env (B = 1)")
    ax.loglog(n, tp, "s--", label="PettingZoo ParallelEnv")
    ax.loglog(n, tv[-1] * n / n[-1], ":", color="gray", label="linear in N")
    ax.axhline(5.0, color="red", lw=0.8, label="200 env-steps/s")
    ax.set_xlabel("robots in the swarm, N")
    ax.set_ylabel("time per step [ms]")
    ax.set_title("formation_env: one swarm, degree-14 star")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (also ``formation-env bench``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run_from_args(parser.parse_args(argv))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options shared by ``python -m benchmarks.bench_envs`` and ``formation-env bench``."""
    parser.add_argument("--quick", action="store_true", help="fewer rounds and steps")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--plot", default=None, help="write the log-log scaling plot here")


def run_from_args(args: argparse.Namespace) -> int:
    """Run, print the table (or JSON) and optionally write the plot."""
    res = run_benchmark(quick=args.quick)
    if args.plot:
        plot_scaling(res, args.plot)
    print(json.dumps(res, indent=2, default=str) if args.json else format_table(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
