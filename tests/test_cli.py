"""The command line's conventions: one-line errors (exit 2), Ctrl-C (exit 130), a checked
``--out`` that governs every file, atomic result sets, progress bars, ``--version``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from checkpoint_files import rewrite_zip

from formation_env.cli import main
from formation_env.cli.commands import _io

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "training" / "checkpoints" / "star6.zip"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.setdefault("MPLBACKEND", "Agg")
    env.setdefault("SDL_VIDEODRIVER", "dummy")
    env.pop("TQDM_DISABLE", None)
    return env


def _one_line_error(capsys: pytest.CaptureFixture[str], rc: int, *needles: str) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err and "rror: Error" not in err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def _has_sb3() -> bool:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return False
    return True


needs_sb3 = pytest.mark.skipif(not _has_sb3(), reason="needs the train extra")


# ------------------------------------------------------------------ one-line errors
BAD_INPUT = [
    (["basin", "--shape", "ellipse", "--starts", "0"], "--starts"),
    (["basin", "--shape", "ellipse", "--t-max", "0"], "--t-max"),
    (["basin", "--shape", "ellipse", "--t-max", "nan"], "--t-max"),
    (["basin", "--shape", "ellipse", "--tol", "-1"], "--tol"),
    (["basin", "--shape", "ellipse", "--seed", "-1"], "--seed"),
    (["basin", "--shape", "ellipse", "--t-max", "1e9"], "GiB"),
    (["basin", "--shape", "ellipse", "--starts", str(10**8)], "GiB"),
    (["basin", "--shape", "ellipse", "--starts", "abc"], "--starts"),
    (["basin", "--shape", "bogus", "--no-figure"], "bogus"),
    (["render", "--task", "bogus"], "unknown task"),
    (["render", "--out", "animation"], "extension"),
    (["render", "--out", "animation.avi"], ".gif"),
    (["render", "--policy", "greedy", "--out", "a.gif"], "unknown policy"),
    (["render", "--steps", "0", "--out", "a.gif"], "--steps"),
    (["render", "--policy", "ppo:/nonexistent_dir/star6.zip", "--out", "a.gif"],
     "/nonexistent_dir/star6.zip"),
    (["shapes", "--shape", "bogus"], "bogus"),
    (["paper", "--seeds", "-1"], "--seeds"),
    (["paper", "--ablation"], "--ablation"),
    (["evaluate", "--policy", "greedy"], "unknown policy"),
    (["evaluate", "--episodes", "0"], "--episodes"),
    (["evaluate", "--policy", "ppo:/nonexistent_dir/star6.zip"], "/nonexistent_dir/star6.zip"),
    (["bench", "--rounds"], "--rounds"),
]  # fmt: skip


@pytest.mark.parametrize(("argv", "needle"), BAD_INPUT, ids=[" ".join(a) for a, _ in BAD_INPUT])
def test_bad_input_is_one_line_with_exit_code_2(argv, needle, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _one_line_error(capsys, main(argv), needle)
    assert not [p for p in tmp_path.iterdir()], "nothing may be written on bad input"


def test_junk_contour_file_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    junk = tmp_path / "junk.csv"
    junk.write_text("a,b\nfoo,bar\n1\n")
    _one_line_error(capsys, main(["shapes", "--shape", str(junk), "--out", "o"]), "junk.csv")
    assert not (tmp_path / "o").exists()


TRAIN_BAD = [
    (["--task", "bogus"], "unknown task"),
    (["--num-swarms", "0"], "--num-swarms"),
    (["--n-steps", "0"], "--n-steps"),
    (["--batch-size", "0"], "--batch-size"),
    (["--learning-rate", "nan"], "--learning-rate"),
    (["--w-distance", "-1"], "--w-distance"),
    (["--resume", "missing.zip"], "missing.zip"),
    (["--total-timesteps", "0"], "--total-timesteps"),
    (["--gamma", "2"], "--gamma"),
    (["--run-name", "../../x"], "--run-name"),
    (["--run-name", "/abs"], "--run-name"),
]


@needs_sb3
@pytest.mark.parametrize(("flags", "needle"), TRAIN_BAD, ids=[" ".join(f) for f, _ in TRAIN_BAD])
def test_train_validates_before_the_run_folder(flags, needle, tmp_path, monkeypatch, capsys):
    import formation_env.training.ppo

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(formation_env.training.ppo, "train", _no_work)
    rc = main(["train", "--out", "runs", *flags])
    _one_line_error(capsys, rc, needle)
    assert not (tmp_path / "runs").exists()
    assert not list(tmp_path.parent.glob("x"))


def _no_work(*args, **kwargs):
    raise AssertionError("the work started before the options were checked")


def test_error_line_drops_a_doubled_error_prefix():
    line = _io.error_line("formation-env x", ValueError("Error: bad value\nsecond line"))
    assert line == "formation-env x: error: bad value; second line"


def test_evaluate_help_prints_a_plain_percent(capsys):
    assert main(["evaluate", "--help"]) == 0
    out = capsys.readouterr().out
    assert "95 %" in out and "%%" not in out


# ------------------------------------------------------------------ checkpoints
def _edit_json(member: str, change):
    def edit(members):
        doc = json.loads(members[member])
        change(doc)
        members[member] = json.dumps(doc).encode()

    return edit


def _bad_checkpoint(kind: str, tmp_path: Path) -> tuple[Path, str]:
    path = tmp_path / f"{kind}.zip"
    if kind == "missing":
        return path, "no PPO checkpoint"
    if kind == "corrupt":
        path.write_bytes(SHIPPED.read_bytes()[: SHIPPED.stat().st_size // 2])
        return path, "not a readable zip"
    if kind == "crc":
        raw = bytearray(SHIPPED.read_bytes())
        with zipfile.ZipFile(SHIPPED) as z:
            info = z.getinfo("policy.pth")
        start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 10
        raw[start : start + 16] = bytes(16)
        path.write_bytes(bytes(raw))
        return path, "corrupt"
    if kind == "normaliser":

        def shrink(doc):
            doc["vecnormalize"]["obs_rms"]["mean"] = [0.0] * 10

        rewrite_zip(SHIPPED, path, _edit_json("formation_env.json", shrink))
        return path, "normalisation statistics"
    if kind == "action3":

        def widen(doc):
            doc["action_space"]["_shape"] = [3]

        rewrite_zip(SHIPPED, path, _edit_json("data", widen))
        return path, "actions of shape (3,)"
    if kind == "a2c":

        def as_a2c(doc):
            for k in ("clip_range", "n_epochs", "batch_size", "clip_range_vf", "target_kl"):
                doc.pop(k, None)

        rewrite_zip(SHIPPED, path, _edit_json("data", as_a2c))
        return path, "not a PPO checkpoint"
    raise AssertionError(kind)


@needs_sb3
@pytest.mark.parametrize("kind", ["missing", "corrupt", "crc", "normaliser", "action3", "a2c"])
def test_bad_checkpoints_are_one_line_naming_the_file(kind, tmp_path, monkeypatch, capsys):
    import importlib

    evaluate_module = importlib.import_module("formation_env.baselines.evaluate")
    monkeypatch.setattr(evaluate_module, "compare", _no_work)
    path, problem = _bad_checkpoint(kind, tmp_path)
    rc = main(["evaluate", "--policy", f"ppo:{path}", "--task", "star6", "--out",
               str(tmp_path / "out")])  # fmt: skip
    _one_line_error(capsys, rc, path.name, problem)


@needs_sb3
def test_a_real_a2c_zip_is_refused(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import A2C

    from formation_env.training.policy import check_checkpoint

    model = A2C("MlpPolicy", gym.make("Pendulum-v1"), n_steps=4, device="cpu")
    model.save(tmp_path / "a2c.zip")
    with pytest.raises(ValueError, match=r"a2c\.zip: not a PPO checkpoint"):
        check_checkpoint(tmp_path / "a2c.zip")


@needs_sb3
def test_checkpoint_path_with_a_folder_is_literal(tmp_path, capsys):
    from formation_env.training.policy import resolve_checkpoint

    with pytest.raises(FileNotFoundError, match="nonexistent_dir"):
        resolve_checkpoint("/nonexistent_dir/star6.zip")
    with pytest.raises(FileNotFoundError):
        resolve_checkpoint(tmp_path / "star6.zip")
    assert resolve_checkpoint("star6").name == "star6.zip"  # a bare name: the shipped one
    _io.preflight_policies(["ppo:star6"], "formation-env evaluate")
    err = capsys.readouterr().err
    assert "shipped" in err and "star6.zip" in err
    _io.preflight_policies([f"ppo:{SHIPPED}"], "formation-env evaluate")
    assert capsys.readouterr().err == ""  # a path given as such is no note


# ------------------------------------------------------------------ --out
def _out_file(tmp_path: Path) -> str:
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    return str(blocker / "sub")


UNWRITABLE = {
    "basin": (["basin", "--shape", "ellipse"], ("formation_env.baselines.basin", "basin_study")),
    "paper": (["paper"], ("formation_env.baselines.paper", "run_paper")),
    "shapes": (["shapes"], ("formation_env.cli.commands.shapes", "draw_shapes")),
    "evaluate": (["evaluate", "--policy", "zero"], ("formation_env.baselines.evaluate", "compare")),
    "evaluate --main": (["evaluate", "--main"], ("formation_env.baselines.evaluate", "compare")),
    "render": (["render", "--policy", "zero"], ("formation_env.cli.commands.render",
                                                 "render_episode")),
    "train": (["train"], ("formation_env.training.ppo", "train")),
}  # fmt: skip


@pytest.mark.parametrize("name", list(UNWRITABLE))
def test_unwritable_out_is_refused_before_any_work(name, tmp_path, monkeypatch, capsys):
    import importlib

    argv, (module, attr) = UNWRITABLE[name]
    if name == "train" and not _has_sb3():
        pytest.skip("needs the train extra")
    monkeypatch.setattr(importlib.import_module(module), attr, _no_work)
    out = _out_file(tmp_path)
    if name == "render":
        out += "/x.gif"
    _one_line_error(capsys, main([*argv, "--out", out]), "a_file")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_out_is_refused(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        _one_line_error(capsys, main(["paper", "--out", str(ro / "x")]), "not writable")
    finally:
        ro.chmod(0o700)


def test_source_checkout_is_detected_only_for_the_running_package(tmp_path):
    assert _io.source_checkout(REPO / "docs") == REPO  # the tests run this tree's package
    fake = tmp_path / "clone"
    (fake / "formation_env").mkdir(parents=True)
    (fake / "pyproject.toml").write_text('[project]\nname = "formation-env"\n')
    assert _io.source_checkout(fake) is None  # another copy of the sources
    assert _io.source_checkout(tmp_path) is None


def test_default_out_outside_the_checkout_is_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out, docs = _io.default_out("paper")
    assert not docs and out.parent == Path("runs") and out.name.startswith("paper-")


def test_evaluate_main_writes_docs_only_with_the_docs_flag(tmp_path, monkeypatch, capsys):
    """In the checkout too, --main writes under runs/; --docs is the explicit step that
    regenerates docs/, and it needs the checkout."""
    from formation_env.cli.commands import evaluate as cmd

    for where in (tmp_path, REPO):
        monkeypatch.chdir(where)
        _, _, _, out, docs = cmd._plan(_parse(["evaluate", "--main", "--episodes", "1"]))
        assert not docs and out.parts[0] == "runs" and out.name.startswith("evaluate-")
    _, _, _, out, docs = cmd._plan(_parse(["evaluate", "--main", "--docs", "--episodes", "1"]))
    assert docs and out == REPO / "docs"
    monkeypatch.chdir(tmp_path)
    _one_line_error(capsys, main(["evaluate", "--main", "--docs"]), "source checkout")
    _one_line_error(capsys, main(["evaluate", "--docs"]), "--main")


def _parse(argv: list[str]):
    from formation_env.cli import _build_parser

    return _build_parser().parse_args(argv)


def test_out_governs_every_file_of_evaluate(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    rc = main(["evaluate", "--policy", "zero", "--task", "single", "--max-cycles", "5",
               "--episodes", "1", "--out", "res"])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]
    names = sorted(p.name for p in (tmp_path / "res").iterdir())
    assert {"eval_results.json", "eval_episodes.csv", "eval_summary.csv"} < set(names)
    figures = [n for n in names if n.endswith(".png")]
    assert len(names) == 5 and len(figures) == 2 and all("single" in n for n in figures)


def test_out_governs_every_file_of_basin_and_shapes(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["basin", "--shape", "ellipse", "--starts", "8", "--t-max", "1", "--out",
                 "b"]) == 0  # fmt: skip
    assert main(["shapes", "--shape", "ellipse", "--out", "s"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b", "s"]
    assert [p.name for p in (tmp_path / "b").iterdir()] == ["basin_ellipse_paper.png"]
    assert [p.name for p in (tmp_path / "s").iterdir()] == ["shapes.png"]


# ------------------------------------------------------------------ atomic results
def test_result_set_is_all_or_nothing(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.json").write_text("old a")
    (out / "b.csv").write_text("old b")
    with pytest.raises(KeyboardInterrupt), _io.ResultSet(out) as rs:
        Path(rs.path("a.json")).write_text("new a")
        Path(rs.path("b.csv")).write_text("new b, half")
        raise KeyboardInterrupt
    assert sorted(p.name for p in out.iterdir()) == ["a.json", "b.csv"]
    assert (out / "a.json").read_text() == "old a" and (out / "b.csv").read_text() == "old b"
    with _io.ResultSet(out) as rs:
        Path(rs.path("a.json")).write_text("new a")
        Path(rs.path("b.csv")).write_text("new b")
        rs.commit()
    assert sorted(p.name for p in out.iterdir()) == ["a.json", "b.csv"]
    assert (out / "b.csv").read_text() == "new b"


def test_an_interrupted_first_run_leaves_no_folder(tmp_path):
    with pytest.raises(KeyboardInterrupt), _io.ResultSet(tmp_path / "new") as rs:
        Path(rs.path("a.json")).write_text("x")
        raise KeyboardInterrupt
    assert not (tmp_path / "new").exists()


def test_atomic_path_keeps_the_old_file(tmp_path):
    target = tmp_path / "movie.gif"
    target.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt), _io.atomic_path(target) as tmp:
        assert tmp.suffix == ".gif" and tmp.parent == tmp_path
        tmp.write_bytes(b"ne")
        raise KeyboardInterrupt
    assert target.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [target]


@needs_sb3
def test_interrupted_checkpoint_save_keeps_the_previous_file(tmp_path):
    from formation_env.training.callbacks import save_checkpoint

    class Model:
        num_timesteps = 1

        def save(self, path):
            Path(path).write_bytes(b"PK half")
            raise KeyboardInterrupt

        def get_env(self):
            return None

    final = tmp_path / "final.zip"
    final.write_bytes(b"previous")
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(Model(), final)
    assert final.read_bytes() == b"previous" and sorted(tmp_path.iterdir()) == [final]


_SLOW_WRITE = r"""
import signal, sys, time
from pathlib import Path
# Ctrl-C raises KeyboardInterrupt here even where the test runs with SIGINT ignored (a
# background job of a non-interactive shell starts so, and Python then keeps it ignored)
signal.signal(signal.SIGINT, signal.default_int_handler)
import formation_env.baselines.report as report
real = report.write_csv
marker = Path(sys.argv[1])

def slow_write_csv(results, episodes_path, summary_path):
    Path(episodes_path).write_text("task,policy,seed\nsingle,zero")  # a half-written file
    marker.write_text("writing")
    time.sleep(120)
    real(results, episodes_path, summary_path)

report.write_csv = slow_write_csv
from formation_env.cli import main
sys.exit(main(sys.argv[2:]))
"""


def test_sigint_mid_write_leaves_the_previous_result_set(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    old = {"eval_results.json": '{"old": true}\n', "eval_episodes.csv": "old\n",
           "eval_summary.csv": "old\n"}  # fmt: skip
    for name, text in old.items():
        (out / name).write_text(text)
    marker = tmp_path / "marker"
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_WRITE, str(marker), "evaluate", "--policy", "zero",
         "--task", "single", "--max-cycles", "5", "--episodes", "1", "--no-figures",
         "--out", str(out), "--force"],
        cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 600
    while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert marker.exists(), proc.communicate()[1]
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "interrupted" in lines[0], err
    assert {p.name: p.read_text() for p in out.iterdir()} == old  # no mixed set, no staging


_INTERRUPT_COMMIT = r"""
import os, signal, sys
from pathlib import Path
from formation_env.cli.commands import _io

def run(args):
    with _io.ResultSet(sys.argv[1]) as rs:
        for name in ("a", "b", "c"):
            Path(rs.path(name)).write_text("new")
        real = os.replace
        def replace_and_interrupt(src, dst):
            real(src, dst)
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C between two renames
        os.replace = replace_and_interrupt
        rs.commit()
    return 0

sys.exit(_io.run_guarded(run, None, "formation-env test"))
"""


def test_sigint_during_commit_finishes_the_set_then_exits_130(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-c", _INTERRUPT_COMMIT, str(tmp_path / "o")],
        env=_env(), capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "interrupted" in proc.stderr
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["a", "b", "c"]


# ------------------------------------------------------------------ progress bars
_BAR = "from formation_env._progress import progress_bar\nfor _ in progress_bar(range(3), desc='BAR'): pass\n"  # noqa: E501


def _bar_output(stderr_is_tty: bool, extra_env: dict[str, str] | None = None) -> str:
    env = _env()
    env.update(extra_env or {})
    if not stderr_is_tty:
        proc = subprocess.run([sys.executable, "-c", _BAR], env=env, capture_output=True,
                              text=True, timeout=120)  # fmt: skip
        return proc.stderr
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    # a real terminal has a width (tqdm draws nothing into 0 columns)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    try:
        proc = subprocess.Popen([sys.executable, "-c", _BAR], env=env, stderr=slave)
        proc.wait(timeout=120)
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:
                break
            if not data:
                break
            chunks.append(data)
        return b"".join(chunks).decode(errors="replace")
    finally:
        os.close(master)


def test_progress_bar_follows_tqdm_detection():
    assert "BAR" not in _bar_output(stderr_is_tty=False)
    assert "BAR" in _bar_output(stderr_is_tty=True)
    assert "BAR" not in _bar_output(stderr_is_tty=True, extra_env={"TQDM_DISABLE": "1"})


def test_basin_shows_no_bar_when_stderr_is_not_a_terminal(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "formation_env", "basin", "--shape", "ellipse", "--starts", "8",
         "--t-max", "1", "--no-figure"],
        cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "\r" not in proc.stderr and "it/s" not in proc.stderr and "step/s" not in proc.stderr


# ------------------------------------------------------------------ entry points
def test_version_flag(capsys):
    import formation_env

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"formation-env {formation_env.__version__}"


def test_python_dash_m_runs_the_cli(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "formation_env", "--help"], cwd=tmp_path,
                          env=_env(), capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0 and "formation-env" in proc.stdout and "evaluate" in proc.stdout
    proc = subprocess.run([sys.executable, "-m", "formation_env", "--version"], cwd=tmp_path,
                          env=_env(), capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0 and proc.stdout.startswith("formation-env ")
    proc = subprocess.run([sys.executable, "-m", "formation_env", "paper", "--seeds", "-1"],
                          cwd=tmp_path, env=_env(), capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1


# ------------------------------------------------------------------ render
@pytest.mark.parametrize("spec", ["analytic", "robust", "random", "zero", "ppo:ellipse5"])
def test_render_takes_every_policy_spec_of_evaluate(spec, tmp_path, capsys):
    pytest.importorskip("pygame")
    pytest.importorskip("imageio")
    if spec.startswith("ppo:") and not _has_sb3():
        pytest.skip("needs the train extra")
    out = tmp_path / "a.gif"
    rc = main(["render", "--task", "ellipse5", "--policy", spec, "--steps", "6",
               "--frame-skip", "3", "--size", "64", "--out", str(out)])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    assert out.is_file() and sorted(tmp_path.iterdir()) == [out]


def test_render_writes_an_mp4(tmp_path, capsys):
    pytest.importorskip("pygame")
    iio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "a.mp4"
    rc = main(["render", "--task", "ellipse5", "--policy", "zero", "--steps", "8",
               "--frame-skip", "2", "--size", "64", "--out", str(out)])  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    reader = iio.get_reader(out)
    try:
        assert reader.count_frames() == 5 and reader.get_meta_data()["size"] == (64, 64)
    finally:
        reader.close()


@pytest.mark.parametrize("missing", ["imageio", "pygame"])
def test_render_without_the_extra_is_one_line_with_the_hint(missing, tmp_path, monkeypatch,
                                                            capsys):  # fmt: skip
    monkeypatch.setitem(sys.modules, missing, None)
    if missing == "imageio":
        monkeypatch.setitem(sys.modules, "imageio.v3", None)
    rc = main(["render", "--out", str(tmp_path / "a.gif")])
    _one_line_error(capsys, rc, 'pip install -e ".[render]"')


def test_missing_train_extra_hint(monkeypatch, capsys):
    import formation_env.baselines.policies

    monkeypatch.setitem(sys.modules, "formation_env.training.policy", None)
    with pytest.raises(ImportError, match=r'pip install -e "\.\[train\]"'):
        formation_env.baselines.specs.load_policy_spec("ppo:star6", env=None)


def test_warmup_compiles_and_says_so(capsys):
    assert main(["warmup"]) == 0
    err = capsys.readouterr().err
    assert "compiling kernels (first run only" in err and "kernels ready in" in err


def test_atomic_results_get_the_usual_file_mode(tmp_path):
    """Temporary files are private (0600); a result file must not stay so."""
    from formation_env.cli.commands._io import atomic_path

    target = tmp_path / "result.json"
    with atomic_path(target) as tmp:
        tmp.write_text("{}")
    mask = os.umask(0)
    os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~mask
