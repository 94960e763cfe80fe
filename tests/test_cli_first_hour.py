"""The command line as a new user meets it: defaults, names, outputs, progress and help.

* the defaults are the current (v1) tasks and the reference policy; v0 stays reachable;
* one name per policy, task and metric (the former names are aliases), and the table that
  ``evaluate`` prints has the README table's columns;
* the documented commands, run inside a copy of the checkout, leave ``git status`` clean
  and never replace an earlier run's files;
* ``--help`` is written for users; progress bars stay off when stderr is not a terminal.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from formation_env.cli import SUBCOMMANDS, _build_parser, main
from formation_env.cli.commands import _io

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def _parse(argv: list[str]) -> argparse.Namespace:
    return _build_parser().parse_args(argv)


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


# ------------------------------------------------------------------ defaults and names
def test_evaluate_defaults_to_the_reference_policy_on_star6_v2(tmp_path, monkeypatch):
    from formation_env.cli.commands import evaluate as cmd

    monkeypatch.chdir(tmp_path)
    specs, tasks, episodes, out, docs = cmd._plan(_parse(["evaluate"]))
    assert specs == ["reference"] and [label for label, _ in tasks] == ["Star6-v2"]
    assert episodes == 20 and not docs and out.parts[0] == "runs"
    _, tasks, *_ = cmd._plan(_parse(["evaluate", "--task", "Star6-v0"]))
    assert [label for label, _ in tasks] == ["Star6-v0"]  # v0 by its id


def test_render_draws_star6_v1_and_train_defaults_to_v2():
    ns = _parse(["render"])  # the README's figure (the v1 and v2 tasks move alike)
    assert ns.task == "Star6-v1" and ns.policy == "reference"
    pytest.importorskip("stable_baselines3")
    from formation_env.training import ppo, rllib_ppo

    assert ppo.Args().task == "Ellipse5-v2" and rllib_ppo.Args().task == "Ellipse5-v2"
    assert _parse(["train"]).task == "Ellipse5-v2"


@pytest.mark.parametrize(
    ("old", "new"), [("robust", "reference"), ("analytic", "paper"), ("auto", "reference")]
)
def test_former_policy_names_are_aliases_of_one_results_row(old, new):
    from formation_env.baselines import make_env
    from formation_env.baselines.analytic import AnalyticPolicy
    from formation_env.baselines.specs import load_policy_spec, policy_label
    from formation_env.baselines.tasks import resolve_task

    assert policy_label(old) == policy_label(new) == new
    env = make_env(resolve_task("Star6-v1")[1])
    a, b = load_policy_spec(old, env), load_policy_spec(new, env)
    assert isinstance(a, AnalyticPolicy) and type(a) is type(b) and a.mode == b.mode


@pytest.mark.parametrize("name", ["Star6-v1", "star6_v1", "formation_env/Star6-v1", "STAR6-V1"])
def test_every_spelling_of_a_task_gives_its_id(name):
    from formation_env.baselines.tasks import resolve_task, task_stem

    label, _ = resolve_task(name)
    assert label == "Star6-v1" and task_stem(label) == "star6_v1"


def test_the_readme_table_has_the_columns_evaluate_prints(tmp_path, monkeypatch):
    """One function builds the printed table and the results page's summary; the README's
    main table is a copy of it and must keep its header."""
    from formation_env.baselines.report import SUMMARY_COLUMNS, table_header

    header = "| " + " | ".join(table_header(SUMMARY_COLUMNS)) + " |"
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert header in readme, header
    results = (REPO / "docs" / "results.md").read_text(encoding="utf-8")
    assert header in results, header

    monkeypatch.chdir(tmp_path)
    rc, out, err = _run(
        ["evaluate", "--task", "Ellipse5-v1", "--episodes", "1", "--max-cycles", "5",
         "--no-figures"]
    )  # fmt: skip
    assert rc == 0, err
    printed = re.split(r"\s{2,}", out.splitlines()[0].strip())
    assert printed == table_header(SUMMARY_COLUMNS)


def test_docs_use_the_current_names():
    """The README and docs/ name policies and tasks as the command line prints them."""
    old_policy = re.compile(r"formation-env [^`\n]*--policy\s+\S*\b(analytic|robust)\b")
    old_task = re.compile(r"formation-env [^`\n]*--task\s+[a-z][a-z0-9_]*\b")
    for path in DOCS:
        text = path.read_text(encoding="utf-8")
        for pattern in (old_policy, old_task):
            hits = [m.group(0) for m in pattern.finditer(text)]
            assert not hits, f"{path.name}: {hits}"


# ------------------------------------------------------------------ help
_DEVELOPER_TEXT = re.compile(r"``|:(mod|class|func|data|meth):|::\s*$|\btyro\b|\bWhy\b", re.M)


@pytest.mark.parametrize("command", sorted(SUBCOMMANDS))
def test_help_is_written_for_users(command):
    rc, out, _ = _run([command, "--help"])
    assert rc == 0
    hits = [m.group(0) for m in _DEVELOPER_TEXT.finditer(out)]
    assert not hits, f"formation-env {command} --help: {hits}"


# ------------------------------------------------------------------ outputs
def test_an_out_with_an_earlier_run_is_refused_without_force(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["evaluate", "--policy", "zero", "--task", "single", "--max-cycles", "5",
            "--episodes", "1", "--no-figures", "--out", "res"]  # fmt: skip
    assert _run(argv)[0] == 0
    before = (tmp_path / "res" / "eval_results.json").read_bytes()
    rc, _, err = _run(argv)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "--force" in lines[0], err
    assert (tmp_path / "res" / "eval_results.json").read_bytes() == before
    assert _run([*argv, "--force"])[0] == 0


def test_runs_without_out_get_a_fresh_folder_each(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["evaluate", "--policy", "zero", "--task", "single", "--max-cycles", "5",
            "--episodes", "1", "--no-figures"]  # fmt: skip
    assert _run(argv)[0] == 0 and _run(argv)[0] == 0
    folders = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert len(folders) == 2 and all(f.startswith("evaluate-") for f in folders), folders


def test_render_refuses_an_existing_file_without_force(tmp_path, monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "x.gif").write_bytes(b"earlier")
    argv = ["render", "--steps", "4", "--size", "32", "--out", "x.gif"]
    rc, _, err = _run(argv)
    assert rc == 2 and "--force" in err and (tmp_path / "x.gif").read_bytes() == b"earlier"
    assert _run([*argv, "--force"])[0] == 0


#: the flags that keep every documented command short (argparse keeps a flag's last value)
BUDGET: dict[str, list[str]] = {
    "evaluate": ["--episodes", "2", "--max-cycles", "60", "--no-figures"],
    "render": ["--steps", "12", "--frame-skip", "4", "--size", "96"],
    "basin": ["--starts", "16", "--t-max", "1"],
    "shapes": ["--shape", "ellipse", "--shape", "star"],
    "paper": ["--no-figures"],
    "warmup": [],
    "robotarium": [],
}
#: commands the README and docs name in their text (besides their code blocks)
NAMED_IN_TEXT = [
    "formation-env evaluate --main",
    "formation-env evaluate",
    "formation-env paper",
    "formation-env shapes",
    "formation-env basin --shape spiky_star --law robust",
    "formation-env render --task Star6-v1",
    "formation-env warmup",
]
_SKIP = re.compile(r"<!--\s*skip:.*?-->\s*\n\s*```bash\n.*?```", re.S)
_BASH = re.compile(r"```bash\n(.*?)```", re.S)


def _documented_commands() -> list[list[str]]:
    """Every ``formation-env`` line of the run (not skipped) bash blocks, and the commands
    named in the text."""
    lines = list(NAMED_IN_TEXT)
    for path in DOCS:
        text = _SKIP.sub("", path.read_text(encoding="utf-8"))
        for block in _BASH.findall(text):
            for line in block.replace("\\\n", " ").splitlines():
                for part in line.split("&&"):
                    argv = shlex.split(part, comments=True)
                    if argv and argv[0] == "formation-env" and shlex.join(argv) not in lines:
                        lines.append(shlex.join(argv))
    return [shlex.split(line) for line in lines]


def _git(cwd: Path, *args: str) -> str:
    return subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
        cwd=cwd, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip


@pytest.mark.slow
@pytest.mark.skipif(
    shutil.which("git") is None or not (REPO / ".git").exists(), reason="needs a git checkout"
)
def test_documented_commands_leave_a_checkout_clean(tmp_path, monkeypatch):
    """Each documented command (tiny budget), run twice inside a copy of the checkout that
    counts as the source checkout: ``git status`` stays empty and every run has its own
    folder under the ignored ``runs/``."""
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    copy = tmp_path / "checkout"
    for name in _git(REPO, "ls-files", "-z").split("\0"):
        if name and (REPO / name).is_file():
            (copy / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, copy / name)
    _git(copy, "init", "-q")
    _git(copy, "add", "-A")
    _git(copy, "commit", "-q", "-m", "copy")
    monkeypatch.chdir(copy)
    monkeypatch.setattr(_io, "source_checkout", lambda cwd=None: copy)

    commands = _documented_commands()
    assert any(argv[1:] == ["evaluate", "--main"] for argv in commands)
    folders = 0  # the folders the runs should have made under runs/
    outs: set[str] = set()
    for argv in commands:
        command = argv[1]
        if command not in BUDGET:
            continue
        explicit = "--out" in argv
        for attempt in range(2):
            budget = ["--episodes", "1", "--no-figures"] if "--main" in argv else BUDGET[command]
            rc, out, err = _run([*argv[1:], *budget])
            if explicit and attempt == 1:  # the same --out again: refused, nothing replaced
                assert rc == 2 and "--force" in err, f"{shlex.join(argv)}: {err[-2000:]}"
            else:
                assert rc == 0, f"{shlex.join(argv)}: {out[-1000:]}\n{err[-2000:]}"
        status = _git(copy, "status", "--porcelain")
        assert status == "", f"{shlex.join(argv)} changed tracked files:\n{status}"
        if explicit:
            outs.add(Path(argv[argv.index("--out") + 1]).parts[1])
        elif command != "warmup":
            folders += 2
    runs = sorted(p.name for p in (copy / "runs").iterdir())
    assert len(runs) == folders + len(outs), runs


# ------------------------------------------------------------------ progress
def test_warmup_shows_no_bar_when_stderr_is_not_a_terminal():
    proc = subprocess.run(
        [sys.executable, "-m", "formation_env", "warmup"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "kernels:" not in proc.stderr and "\r" not in proc.stderr, proc.stderr
    assert "kernels ready" in proc.stderr


def test_progress_bars_show_on_a_terminal(monkeypatch):
    """The same helper draws a bar when stderr is a terminal (tqdm's own detection)."""
    from formation_env._progress import progress_kwargs

    monkeypatch.delenv("TQDM_DISABLE", raising=False)
    assert progress_kwargs(True) == {"disable": None}
    assert progress_kwargs(False) == {"disable": True}
