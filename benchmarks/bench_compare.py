"""This tree against another git revision of the package, in fresh processes, as ratios.

Run: ``formation-env bench --compare REV [--rounds K] [--quick] [--json] [--out FILE]``
(or ``python -m benchmarks.bench_compare REV ...``).

Why a separate mode: the machine this package is developed on has 2 cores shared with other
jobs, so an absolute figure moves by 2x from minute to minute and a figure from yesterday
says nothing about a change made today. A regression shows up only as a ratio of two
trees measured under the same load. So:

* REV is materialised with ``git archive REV`` into a temporary folder (the checkout is
  never touched; ``git status`` stays as it was); "ours" is this working tree, uncommitted
  changes included.
* Each round runs one fresh process per side, alternating, the order swapped every round,
  so neither side always runs first after the other's caches. A fresh process each time
  means one side's allocations, numba dispatchers and threads cannot leak into the other's
  figures, and each imports its own tree's ``formation_env`` (``PYTHONPATH`` first).
* Each side has its own ``NUMBA_CACHE_DIR`` (a temporary folder reused across the
  rounds), filled by one untimed warm-up process per side: compilation is paid once and
  excluded, and one side's kernels are never served to the other.
* The child (:func:`child_main`, this file run by path) times a fixed set of small cases
  with the process clock (``time.process_time``: CPU seconds of the process, which another
  job's load changes far less than the wall clock) and the wall clock, and prints JSON.
  It uses only the public API that older revisions have too (``gymnasium.make_vec`` on
  the registered ids, ``formation_env.parallel_env``); a case the other tree cannot build
  is reported as "n/a", not as a crash.
* numba runs one thread in the children (``--threads`` changes it): with the process
  clock, the cost of a step is what is compared, and a spinning thread pool on a loaded
  machine would add noise, not cost.

The table gives, per case, the median over rounds of the per-round ratio ours/theirs
(throughput: above 1 this tree is faster) and its spread (min-max over rounds).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "CASES",
    "Case",
    "CompareOptions",
    "CompareError",
    "add_arguments",
    "child_main",
    "format_compare",
    "main",
    "materialise",
    "run_compare",
    "run_from_args",
]

#: rounds of a full and of a ``--quick`` comparison
ROUNDS, QUICK_ROUNDS = 7, 3
#: the fraction of each case's steps that ``--quick`` times
QUICK_STEPS_SCALE = 0.5
#: seconds one child may take (a cold warm-up child compiles every kernel: ~40 s here)
CHILD_TIMEOUT_S = 900
#: this file's tree: "ours" by default
HERE = Path(__file__).resolve().parents[1]


class CompareError(ValueError):
    """Bad input of ``--compare`` (a bad revision, no git checkout): one line, exit 2.

    A ``ValueError``, so the CLI's guard (``run_guarded``) reports it as one line with exit
    code 2, as it does the CLI's own ``CommandError``; ``main`` here does the same.
    """


# ---------------------------------------------------------------------- cases
@dataclass(frozen=True)
class Case:
    """One timed case of the child.

    Attributes:
        name: the key in the JSON.
        label: the table's row, with its unit.
        kind: ``"vector"`` (``gymnasium.make_vec`` on ``env_id``) or ``"parallel"``
            (``formation_env.parallel_env``).
        kwargs: the env's keyword arguments.
        env_id: the Gymnasium id of a vector case.
        num_envs: B of a vector case.
        work: units of work per step (agent-steps of a vector case, 1 env-step else).
        steps: timed steps of a full run.
        warmup: untimed steps before them (first allocations, caches).
    """

    name: str
    label: str
    kind: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    env_id: str = ""
    num_envs: int = 1
    work: int = 1
    steps: int = 100
    warmup: int = 5


_STAR5 = {"shape": "star", "n_robots": 5, "max_cycles": 10**9}
#: the cases, each timed for 0.2-0.5 s of a full run here (shorter rounds spread the ratio
#: by ±30 % on this shared machine); kept to what older revisions build with the same
#: public calls, so that a ratio compares like with like
CASES: tuple[Case, ...] = (
    Case(
        "vector_v0", "vector env B=4096 N=5 v0 star [agent-steps/s]", "vector",
        dict(_STAR5), "formation_env/Formation-v0", 4096, 4096 * 5, 20, 3,
    ),
    Case(
        "vector_v1", "vector env B=4096 N=5 v1 star [agent-steps/s]", "vector",
        dict(_STAR5), "formation_env/Formation-v1", 4096, 4096 * 5, 20, 3,
    ),
    Case(
        "parallel_star6", "PettingZoo N=6 star v0 [env-steps/s]", "parallel",
        {"shape": "star", "n_robots": 6, "max_cycles": 10**9}, steps=2000, warmup=50,
    ),
    Case(
        "parallel_moving_v1", "PettingZoo Moving-v1 [env-steps/s]", "parallel",
        {"task": "Moving-v1"}, steps=1000, warmup=50,
    ),
    Case(
        "swarm_1000", "one swarm N=1000 v0 star [env-steps/s]", "vector",
        {"shape": "star", "n_robots": 1000, "max_cycles": 10**9}, "formation_env/Formation-v0",
        1, 1, 300, 10,
    ),
)  # fmt: skip


def _build(case: Case) -> Callable[[], None]:
    """The case's step function on pre-drawn random actions (drawn outside the clock).

    A PettingZoo env is reset when its episode ends (``Moving-v1`` runs its own 1200-step
    episodes: a schedule's shapes are checked at every step of the episode when the env
    is built, so ``max_cycles=10**9`` would take hours there).
    """
    import numpy as np

    rng = np.random.default_rng(0)
    if case.kind == "vector":
        import gymnasium

        import formation_env  # registers the ids

        venv = gymnasium.make_vec(
            case.env_id,
            num_envs=case.num_envs,
            vectorization_mode="vector_entry_point",
            **case.kwargs,
        )
        venv.reset(seed=0)
        shape = venv.action_space.shape
        vacts = [rng.uniform(-1, 1, shape).astype(np.float32) for _ in range(4)]
        k = [0]

        def vstep() -> None:
            venv.step(vacts[k[0] % 4])
            k[0] += 1

        return vstep
    import formation_env

    env = formation_env.parallel_env(**case.kwargs)
    env.reset(seed=0)
    pacts = [
        {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents}
        for _ in range(16)
    ]
    j = [0]

    def pstep() -> None:
        if not env.agents:
            env.reset()
        env.step(pacts[j[0] % 16])
        j[0] += 1

    return pstep


def _time_case(case: Case, scale: float) -> dict[str, Any]:
    """Per-step process and wall seconds of one case, or ``{"error": why}``.

    The garbage collector is paused while the clock runs, as ``timeit`` does.
    """
    steps = max(1, round(case.steps * scale))
    try:
        step = _build(case)
        for _ in range(max(1, round(case.warmup * min(1.0, scale)))):
            step()
        enabled = gc.isenabled()
        gc.disable()
        try:
            p0, w0 = time.process_time(), time.perf_counter()
            for _ in range(steps):
                step()
            p1, w1 = time.process_time(), time.perf_counter()
        finally:
            if enabled:
                gc.enable()
    except Exception as exc:  # a case this tree cannot build or run: "n/a"
        text = " ".join(str(exc).split())[:160]
        return {"error": f"{type(exc).__name__}: {text}"}
    # a clock that did not tick (a coarse process clock, a tiny test budget) counts as one
    # nanosecond, so that a ratio stays finite
    return {
        "process_s": max(p1 - p0, 1e-9) / steps,
        "wall_s": max(w1 - w0, 1e-9) / steps,
        "steps": steps,
    }


def _drop_editable_finders() -> None:
    """Remove setuptools' editable-install finders from ``sys.meta_path``.

    Why: the venv's editable install of *this* tree maps ``formation_env`` and its
    subpackages by name. A module that the other tree lacks would be found there, and the
    child would quietly run a mix of the two trees.
    """
    sys.meta_path[:] = [
        f for f in sys.meta_path if not getattr(f, "__module__", "").startswith("__editable__")
    ]


def child_main(argv: list[str]) -> int:
    """Time the cases in this process and print ``{"cases": {...}}`` as one JSON line.

    ``argv``: ``TREE SCALE NAMES``: the tree whose ``formation_env`` must be the one
    imported, the steps' scale and the comma-separated case names.
    """
    tree, scale, names = Path(argv[0]).resolve(), float(argv[1]), argv[2].split(",")
    _drop_editable_finders()
    sys.path.insert(0, str(tree))
    import warnings

    # the v0 and v1 ids are "out of date" for gymnasium: measured on purpose
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    import formation_env

    where = Path(formation_env.__file__).resolve()
    if tree not in where.parents:
        print(f"formation_env imported from outside the tree under test: {where}", file=sys.stderr)
        return 3
    by_name = {c.name: c for c in CASES}
    out = {name: _time_case(by_name[name], scale) for name in names}
    print(json.dumps({"cases": out}))
    return 0


# ---------------------------------------------------------------------- git
def _git(repo: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """``git -C repo args``, output captured (git's own messages never reach the user)."""
    return subprocess.run(
        ["git", "-C", str(repo), *args], capture_output=True, text=True, check=check
    )


def _repo_root(tree: Path) -> Path:
    """The git checkout holding ``tree``.

    Raises:
        CompareError: ``tree`` is not in a git checkout, or git is not installed.
    """
    try:
        out = _git(tree, "rev-parse", "--show-toplevel", check=False)
    except OSError:
        raise CompareError("--compare needs git, which is not installed") from None
    if out.returncode != 0:
        raise CompareError(
            f"--compare needs a git checkout: {tree.name!r} is not in one (run it from a clone)"
        )
    return Path(out.stdout.strip()).resolve()


def _resolve(repo: Path, rev: str) -> str:
    """The commit id of ``rev``.

    Raises:
        CompareError: ``rev`` names no commit of the checkout.
    """
    spec = f"{rev}^{{commit}}"
    out = _git(repo, "rev-parse", "--verify", "--quiet", "--end-of-options", spec, check=False)
    if out.returncode != 0 or not out.stdout.strip():
        raise CompareError(f"--compare {rev!r} is not a commit of this checkout")
    return out.stdout.strip()


def materialise(repo: Path, commit: str, dest: Path) -> Path:
    """Extract the tree of ``commit`` into ``dest`` with ``git archive`` (no checkout change).

    Raises:
        CompareError: the archive fails, or the revision has no ``formation_env`` package.
    """
    dest.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        ["git", "-C", str(repo), "archive", "--format=tar", commit],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None
    with tarfile.open(fileobj=proc.stdout, mode="r|") as tar:
        if hasattr(tarfile, "data_filter"):  # Python >= 3.10.12 / 3.11.4
            tar.extractall(dest, filter="data")
        else:  # pragma: no cover - older interpreters; git's own archive
            tar.extractall(dest)
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    if proc.wait() != 0:
        raise CompareError(f"git archive {commit[:12]} failed: {err.strip() or 'no reason given'}")
    if not (dest / "formation_env" / "__init__.py").is_file():
        raise CompareError(f"revision {commit[:12]} has no formation_env package")
    return dest


# ---------------------------------------------------------------------- parent
@dataclass(frozen=True)
class CompareOptions:
    """What ``--compare`` runs.

    Attributes:
        rev: the other revision (anything ``git rev-parse`` takes).
        rounds: fresh-process pairs; the ratio is the median over them.
        quick: fewer steps per case (and :data:`QUICK_ROUNDS` rounds unless ``rounds``).
        threads: numba threads of the children.
        tree: "ours": the working tree that is compared (default: this file's tree).
        cases: the case names (default: all of :data:`CASES`).
        steps_scale: the fraction of each case's steps (default: 1, or
            :data:`QUICK_STEPS_SCALE` with ``quick``); tests use tiny ones.
        progress: a progress bar (shown only on a terminal).
    """

    rev: str
    rounds: int | None = None
    quick: bool = False
    threads: int = 1
    tree: Path = HERE
    cases: tuple[str, ...] = tuple(c.name for c in CASES)
    steps_scale: float | None = None
    progress: bool = True


@dataclass
class _Side:
    """One side of the comparison: its tree, its own numba cache, its children's JSON."""

    name: str
    tree: Path
    cache: Path
    runs: list[dict[str, Any]] = field(default_factory=list)


def _run_child(side: _Side, opts: CompareOptions, scale: float) -> dict[str, Any]:
    """One fresh process of one side; its JSON."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(
        PYTHONPATH=str(side.tree),
        NUMBA_CACHE_DIR=str(side.cache),
        NUMBA_NUM_THREADS=str(opts.threads),
        PYTHONDONTWRITEBYTECODE="1",
        TQDM_DISABLE="1",
    )
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(side.tree), repr(scale)]
    cmd.append(",".join(opts.cases))
    try:
        proc = subprocess.run(
            cmd, cwd=side.tree, env=env, capture_output=True, text=True, timeout=CHILD_TIMEOUT_S
        )
    except subprocess.TimeoutExpired:
        raise CompareError(
            f"the {side.name} side's benchmark process ran past {CHILD_TIMEOUT_S} s"
        ) from None
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        tail = " ".join(proc.stderr.strip().splitlines()[-1:]) or f"exit code {proc.returncode}"
        raise CompareError(f"the {side.name} side's benchmark process failed: {tail}")
    return json.loads(lines[-1])["cases"]


def _order(rounds: int) -> Iterator[tuple[int, int]]:
    """(round, side index) in run order: ours first in even rounds, theirs in odd ones."""
    for r in range(rounds):
        for s in (0, 1) if r % 2 == 0 else (1, 0):
            yield r, s


def _summary(name: str, ours: list[dict[str, Any]], theirs: list[dict[str, Any]]) -> dict[str, Any]:
    """One case over the rounds: median rates, the per-round ratios' median and spread."""
    case = next(c for c in CASES if c.name == name)
    row: dict[str, Any] = {"name": name, "label": case.label, "work": case.work}
    errors = {
        side: next((r[name]["error"] for r in runs if "error" in r[name]), None)
        for side, runs in (("ours", ours), ("theirs", theirs))
    }
    for side, runs in (("ours", ours), ("theirs", theirs)):
        rates = [] if errors[side] else [case.work / r[name]["process_s"] for r in runs]
        row[f"{side}_rate"] = statistics.median(rates) if rates else None
        row[f"{side}_error"] = errors[side]
    if errors["ours"] or errors["theirs"]:
        row.update(ratio=None, ratio_min=None, ratio_max=None, wall_ratio=None)
        return row
    ratios = [t[name]["process_s"] / o[name]["process_s"] for o, t in zip(ours, theirs)]
    walls = [t[name]["wall_s"] / o[name]["wall_s"] for o, t in zip(ours, theirs)]
    row.update(
        ratio=statistics.median(ratios),
        ratio_min=min(ratios),
        ratio_max=max(ratios),
        wall_ratio=statistics.median(walls),
        ratios=ratios,
    )
    return row


def run_compare(opts: CompareOptions) -> dict[str, Any]:
    """Compare this tree with ``opts.rev``; returns the results (see :func:`format_compare`).

    Raises:
        CompareError: no git checkout, a bad revision, or a child process that failed.
    """
    unknown = sorted(set(opts.cases) - {c.name for c in CASES})
    if unknown:
        raise CompareError(f"unknown case(s) {unknown}; known: {[c.name for c in CASES]}")
    tree = Path(opts.tree).resolve()
    repo = _repo_root(tree)
    commit = _resolve(repo, opts.rev)
    head = _resolve(repo, "HEAD")
    dirty = bool(_git(repo, "status", "--porcelain", "--untracked-files=no").stdout.strip())
    rounds = opts.rounds or (QUICK_ROUNDS if opts.quick else ROUNDS)
    scale = opts.steps_scale or (QUICK_STEPS_SCALE if opts.quick else 1.0)
    from formation_env._progress import progress_bar

    tmp = Path(tempfile.mkdtemp(prefix="formation-bench-compare-"))
    try:
        sides = (
            _Side("ours", tree, tmp / "cache-ours"),
            _Side("theirs", materialise(repo, commit, tmp / "theirs"), tmp / "cache-theirs"),
        )
        bar = progress_bar(
            total=2 * (rounds + 1), desc="compare", unit="process", leave=False,
            enabled=opts.progress,
        )  # fmt: skip
        with bar:
            for side in sides:  # untimed: fills the side's numba cache (compilation)
                _run_child(side, opts, 1e-9)
                bar.update()
            for _, s in _order(rounds):
                sides[s].runs.append(_run_child(sides[s], opts, scale))
                bar.update()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {
        "rev": opts.rev,
        "commit": commit,
        "ours": {"commit": head, "uncommitted_changes": dirty},
        "rounds": rounds,
        "steps_scale": scale,
        "threads": opts.threads,
        "clock": "process_time",
        "cases": [_summary(n, sides[0].runs, sides[1].runs) for n in opts.cases],
        "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]},
    }


def _fmt_rate(v: float | None) -> str:
    """A rate for the table; "n/a" where the case did not run on that side."""
    return f"{v:12,.0f}" if v is not None and math.isfinite(v) else f"{'n/a':>12s}"


def format_compare(res: dict[str, Any]) -> str:
    """The table: per case, both medians, the ratio ours/theirs, its spread, the wall ratio.

    Every line fits 100 columns.
    """
    ours = res["ours"]["commit"][:9] + (" + changes" if res["ours"]["uncommitted_changes"] else "")
    lines = [
        f"ours: this tree ({ours}); theirs: {res['rev'][:40]} ({res['commit'][:9]})",
        f"{res['rounds']} rounds of fresh processes, one per side, numba threads {res['threads']}",
        f"{'case':<49s} {'ours':>12s} {'theirs':>12s} {'ratio':>6s} {'min-max':>11s} {'wall':>5s}",
    ]
    for r in res["cases"]:
        if r["ratio"] is None:
            ratio, spread, wall = f"{'n/a':>6s}", f"{'':>11s}", f"{'':>5s}"
        else:
            ratio = f"{r['ratio']:6.2f}"
            spread = f"{r['ratio_min']:5.2f}-{r['ratio_max']:<5.2f}"
            wall = f"{r['wall_ratio']:5.2f}"
        lines.append(
            f"{r['label']:<49s} {_fmt_rate(r['ours_rate'])} {_fmt_rate(r['theirs_rate'])} "
            f"{ratio} {spread} {wall}"
        )
    lines.append("ratio: median over rounds of the throughput ours/theirs by process time")
    lines.append(
        "(> 1: this tree is faster); min-max: its spread; wall: the same by the wall clock"
    )
    for r in res["cases"]:
        for side in ("ours", "theirs"):
            if r[f"{side}_error"]:
                lines.append(f"n/a: {r['name']} on {side}: {r[f'{side}_error']}"[:100])
    return "\n".join(lines)


# ---------------------------------------------------------------------- command line
def add_arguments(parser: argparse.ArgumentParser, positional: bool = True) -> None:
    """The options of ``--compare`` (``formation-env bench`` adds them beside its own)."""
    if positional:
        parser.add_argument("rev", help="the git revision to compare this tree with")
        parser.add_argument("--quick", action="store_true", help="3 rounds, fewer steps")
        parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument(
        "--rounds", type=int, default=None, metavar="K",
        help=f"rounds of fresh processes (default {ROUNDS}, {QUICK_ROUNDS} with --quick)",
    )  # fmt: skip
    parser.add_argument(
        "--out", default=None, metavar="FILE",
        help="also write the JSON results to FILE (atomically: complete or untouched)",
    )  # fmt: skip
    parser.add_argument(
        "--threads", type=int, default=1, help="numba threads of the benchmark processes"
    )
    # test-only knobs: another tree than this one, fewer cases, tiny step counts
    parser.add_argument("--tree", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--cases", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--steps-scale", type=float, default=None, help=argparse.SUPPRESS)


def _options(args: argparse.Namespace, rev: str) -> CompareOptions:
    """Validate the flags into :class:`CompareOptions`."""
    for option, value in (("--rounds", args.rounds), ("--threads", args.threads)):
        if value is not None and value < 1:
            raise CompareError(f"{option} must be an integer >= 1, got {value}")
    scale = args.steps_scale
    if scale is not None and not (math.isfinite(scale) and scale > 0):
        raise CompareError(f"--steps-scale must be a finite number > 0, got {scale}")
    kw: dict[str, Any] = {}
    if args.tree:
        kw["tree"] = Path(args.tree)
    if args.cases:
        kw["cases"] = tuple(n.strip() for n in args.cases.split(",") if n.strip())
    return CompareOptions(
        rev=rev, rounds=args.rounds, quick=args.quick, threads=args.threads, steps_scale=scale, **kw
    )


def run_from_args(args: argparse.Namespace, rev: str) -> int:
    """Run the comparison, print the table (or JSON) and write ``--out``."""
    if args.out is not None:
        out = Path(args.out)
        if out.is_dir():
            raise CompareError(f"--out {args.out!r} is a folder: give a file name (compare.json)")
        from formation_env.cli.commands._io import check_writable

        check_writable(out.parent if str(out.parent) else Path("."), option="--out")
    res = run_compare(_options(args, rev))
    text = json.dumps(res, indent=2)
    if args.out is not None:
        from formation_env._atomic import atomic_path

        with atomic_path(args.out) as tmp:
            tmp.write_text(text + "\n", encoding="utf-8")
    print(text if args.json else format_compare(res))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m benchmarks.bench_compare REV``; bad input: one line, exit 2."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        return child_main(argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_from_args(args, args.rev)
    except (ValueError, OSError) as exc:  # CompareError, CommandError, an unwritable --out
        print(f"bench_compare: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
