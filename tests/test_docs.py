"""Every code block of README.md and docs/*.md runs here, or is marked as not run, with a reason.

The conventions, for whoever edits the docs:

* Each file's blocks run in a temporary folder that stands for the repository root: it
  holds copies of the read-only inputs the docs name by a relative path (:data:`INPUTS`,
  e.g. ``docs/data/lake.csv``), and whatever the blocks write stays there.
* ```` ```python ```` blocks run with sybil, in order, one namespace per file (so a block
  may use the names of the blocks above it). A warning that an id is out of date fails
  the block: examples use the current (v1) ids unless they are marked.
* ```` ```bash ```` blocks hold ``formation-env`` command lines only (``\\`` continuations
  and ``&&`` chains allowed, ``#`` comments ignored). Each command runs on a tiny budget:
  the flags of :data:`BUDGET` are appended (argparse keeps a flag's last value), through
  the console script's entry point ``formation_env.cli.main`` in this process (a
  subprocess each would import torch and load the kernels again: ~10 s a line). It must
  return 0.
* A block that must not run (installs packages, trains for minutes, needs a cluster or a
  run's output) is preceded by sybil's skip directive with its reason::

      <!-- skip: next "installs packages" -->

  Its ``formation-env`` commands are still parsed by the command line's own parser and
  its Python is compiled, so their flags and syntax cannot rot either.
* ```` ```text ```` blocks are not code (diagrams, usage synopses).
* Any other fence (no info string, another language), a skip directive without a reason
  or not right above a block, fails: every block is accounted for.

Nothing here writes into the checkout (the last test checks ``git status``).
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
import shutil
import subprocess
import warnings
from pathlib import Path
from unittest import SkipTest

import gymnasium  # noqa: F401  # installs its warning filters before ours (see below)
import pytest
from sybil import Sybil
from sybil.evaluators.skip import Skipper
from sybil.parsers.markdown import CodeBlockParser, PythonCodeBlockParser, SkipParser

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]

#: per subcommand, the flags appended to every documented command line that runs
BUDGET: dict[str, list[str]] = {
    "evaluate": ["--episodes", "2", "--max-cycles", "60", "--no-figures"],
    "render": ["--steps", "12", "--frame-skip", "4", "--size", "96"],
    "basin": ["--starts", "16", "--t-max", "1", "--no-figure"],
    "warmup": [],
    "robotarium": [],  # the export alone writes four small files; --check is marked not run
    "transfer": ["--sizes", "3", "--episodes", "1"],
}
#: read-only inputs that documented commands name by a path relative to the repository root
INPUTS = ("training/checkpoints", "docs/data")
LANGUAGES = ("python", "bash", "text")

FENCE = re.compile(r"^(?P<fence>`{3,}|~{3,})(?P<info>.*)$")
SKIP = re.compile(r"<!--\s*skip:(?P<args>.*?)-->", re.DOTALL)
SKIP_WITH_REASON = re.compile(r'^\s*next\s+"[^"]+"\s*$')


def _fences(text: str) -> list[tuple[int, str]]:
    """(line number of the opening fence, info string) of every fenced block."""
    out: list[tuple[int, str]] = []
    open_fence: str | None = None
    for number, line in enumerate(text.splitlines(), 1):
        m = FENCE.match(line.strip())
        if m is None:
            continue
        fence, info = m.group("fence"), m.group("info").strip()
        if open_fence is None:
            open_fence = fence
            out.append((number, info))
        elif fence[0] == open_fence[0] and len(fence) >= len(open_fence) and not info:
            open_fence = None
    assert open_fence is None, "a fenced block is not closed"
    return out


def _commands(source: str) -> list[list[str]]:
    """The command lines of a bash block, each split into its argv (``&&`` chains split)."""
    out: list[list[str]] = []
    for line in source.replace("\\\n", " ").splitlines():
        argv: list[str] = []
        for token in shlex.split(line, comments=True):
            if token == "&&":
                out.append(argv)
                argv = []
            else:
                argv.append(token)
        if argv:
            out.append(argv)
    return out


def _parse_cli(argv: list[str]) -> None:
    """Parse a documented command line with the command line's own parser (runs nothing)."""
    from formation_env.cli import _build_parser

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            _build_parser().parse_args(argv[1:])
        except SystemExit as exc:
            if exc.code:
                raise AssertionError(f"{shlex.join(argv)}: {err.getvalue().strip()}") from None


def _run_bash_block(example) -> None:
    """The evaluator of bash blocks: runs every ``formation-env`` line on a tiny budget."""
    for argv in _commands(str(example.parsed)):
        if argv[0] != "formation-env":
            raise AssertionError(
                f"{shlex.join(argv)!r} is not a formation-env command: mark the block "
                '<!-- skip: next "reason" --> or make it one'
            )
        command = argv[1] if len(argv) > 1 else ""
        if command not in BUDGET:
            raise AssertionError(
                f"no budget for `formation-env {command}`: add one to BUDGET "
                "or mark the block as not run"
            )
        from formation_env.cli import main

        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main([*argv[1:], *BUDGET[command]])
        assert rc == 0, (
            f"{shlex.join(argv)} (budget {BUDGET[command]}) returned {rc}:\n"
            f"{out.getvalue()[-2000:]}\n{err.getvalue()[-4000:]}"
        )


@pytest.fixture(scope="module")
def checkout_status() -> set[str] | None:
    """The checkout's state before the docs run (None outside a git checkout)."""
    if shutil.which("git") is None or not (REPO / ".git").exists():
        return None
    return _checkout_state()


def _checkout_state() -> set[str]:
    """``git status --porcelain`` entries, and the files under the ignored ``runs/``."""
    status = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=all"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    runs = REPO / "runs"
    written = [f"runs: {p.relative_to(runs)}" for p in runs.rglob("*")] if runs.is_dir() else []
    return {*status, *written}


@pytest.mark.slow
@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(REPO)))
def test_doc_blocks(
    path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, checkout_status: set[str] | None
) -> None:
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    workdir = tmp_path / "root"
    for name in INPUTS:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, workdir / name)
    workdir.mkdir(exist_ok=True)
    monkeypatch.chdir(workdir)

    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    fences = _fences(text)
    for number, info in fences:
        assert info in LANGUAGES, (
            f"{path.name}:{number}: a block must say its language, one of {LANGUAGES}, got {info!r}"
        )
    fence_lines = {number for number, _ in fences}
    for m in SKIP.finditer(text):
        number = text.count("\n", 0, m.start()) + 1
        assert SKIP_WITH_REASON.match(m.group("args")), (
            f'{path.name}:{number}: write <!-- skip: next "reason" --> (a reason is required)'
        )
        below = number + 1
        while below <= len(lines) and not lines[below - 1].strip():
            below += 1
        assert below in fence_lines and dict(fences)[below] != "text", (
            f"{path.name}:{number}: a skip directive must stand right above a code block"
        )

    sybil = Sybil(
        parsers=[
            PythonCodeBlockParser(),
            CodeBlockParser(language="bash", evaluator=_run_bash_block),
            SkipParser(),
        ],
        path=str(REPO),
    )
    document = sybil.parse(path)
    seen: dict[int, str] = {}
    for example in document:
        number = example.line
        if isinstance(example.region.evaluator, Skipper):
            example.evaluate()
            continue
        try:
            with warnings.catch_warnings():
                # gymnasium's import prepends a "once" filter for its own DeprecationWarnings
                # (out-of-date ids), which would shadow this one: it is imported above
                warnings.filterwarnings("error", message=".*out of date")
                example.evaluate()
        except SkipTest:
            source = str(example.parsed)
            if dict(fences).get(number) == "bash":
                for argv in _commands(source):
                    if argv[0] == "formation-env":
                        _parse_cli(argv)
            else:
                compile(source, f"{path.name}:{number}", "exec")
            seen[number] = "marked"
        else:
            seen[number] = "run"
    counts = {k: sum(v == k for v in seen.values()) for k in ("run", "marked")}
    print(f"{path.name}: {counts['run']} run, {counts['marked']} marked not run")
    code_blocks = {number for number, info in fences if info != "text"}
    assert set(seen) == code_blocks, (
        f"{path.name}: blocks not accounted for at lines {sorted(code_blocks - set(seen))}"
    )


def test_docs_leave_checkout_clean(checkout_status: set[str] | None) -> None:
    """Nothing the docs run wrote into the checkout (runs last in this module)."""
    if checkout_status is None:
        pytest.skip("not a git checkout")
    # Entries that went away are work committed meanwhile. Python sources are what other
    # work in the same checkout may change meanwhile; what code in the docs writes is
    # data: figures, results, checkpoints, logs.
    new = {e for e in _checkout_state() - checkout_status if not e.endswith(".py")}
    assert not new, f"the docs run wrote into the checkout: {sorted(new)}"
