"""``formation-env robotarium``: the files it writes, what it refuses, and a run under rps.

Why: the export is what leaves the project for the Robotarium. Its folder must be
complete or untouched (atomic files, ``main.py`` last), it must refuse what it cannot
export in one line (exit 2), its ``main.py`` must run with numpy, scipy and rps only, and
the run must be free of rps's violations.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation_env.baselines import robotarium as export
from formation_env.cli import main

needs_rps = pytest.mark.skipif(
    importlib.util.find_spec("rps") is None or importlib.util.find_spec("cvxopt") is None,
    reason="needs the robotarium extra (rps and cvxopt)",
)


def _one_line_error(capsys: pytest.CaptureFixture[str], rc: int, needle: str) -> None:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert needle in lines[0], err


def test_writes_the_experiment(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "exp"
    rc = main(["robotarium", "--task", "Star6-v2", "--n-robots", "6", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == sorted(export.EXPERIMENT_FILES)
    src = Path(export.portable_module.__file__).read_bytes()
    assert (out / "portable.py").read_bytes() == src  # copied verbatim: one source of truth
    main_py = (out / "main.py").read_text()
    for call in ("Robotarium(", "get_poses()", "set_velocities(", "step()", "call_at_scripts_end()",
                 "create_unicycle_barrier_certificate_with_boundary"):  # fmt: skip
        assert call in main_py
    assert "import formation_env" not in main_py and "from formation_env" not in main_py
    with np.load(out / "experiment.npz", allow_pickle=False) as data:
        header = json.loads(str(data["header_json"]))
        assert data["initial_conditions"].shape == (3, 6)
    assert header["meta"]["n_robots"] == 6
    assert header["params"]["v_max"] == 0.2


def test_a_failed_write_leaves_the_folder_as_it_was(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "exp"
    export.export_experiment("Star6-v2", "reference", 6, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken(*args: object, **kwargs: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(export.np, "savez", broken)
    with pytest.raises(OSError, match="disk full"):
        export.export_experiment("Ellipse5-v2", "reference", 12, out)
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(after) == set(before)  # no temporary file left behind
    assert after["experiment.npz"] == before["experiment.npz"]
    assert after["main.py"] == before["main.py"]  # main.py is written last


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--task", "NoSuchTask-v9"], "unknown task"),
        (["--task", "Switch-v2"], "moving or switching"),
        (["--task", "star6_point"], "point robots"),
        (["--policy", "ppo:training/checkpoints/star6.zip"], "portable numpy"),
        (["--policy", "rllib:runs/x/final"], "portable numpy"),
        (["--policy", "random"], "floor"),
        (["--policy", "nonsense"], "unknown policy"),
        (["--n-robots", "0"], "--n-robots"),
        (["--n-robots", "51"], "1..50"),
        (["--n-robots", "x"], "invalid int"),
        (["--seed", "-1"], "--seed"),
    ],
)
def test_bad_inputs_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    base = {"--task": "Star6-v2", "--out": str(tmp_path / "exp")}
    args = dict(base)
    args.update(dict(zip(argv[::2], argv[1::2])))
    flat = ["robotarium"] + [x for kv in args.items() for x in kv]
    rc = main(flat)
    _one_line_error(capsys, rc, needle)
    assert not (tmp_path / "exp").exists()  # refused before anything is written


def test_an_earlier_export_needs_force(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["robotarium", "--task", "Star6-v2", "--out", str(tmp_path / "exp")]
    assert main(argv) == 0
    capsys.readouterr()
    _one_line_error(capsys, main(argv), "--force")
    assert main([*argv, "--force"]) == 0


def test_out_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "afile"
    f.write_text("x")
    rc = main(["robotarium", "--task", "Star6-v2", "--out", str(f)])
    _one_line_error(capsys, rc, "is a file")


@needs_rps
@pytest.mark.robotarium
def test_main_py_runs_under_rps(tmp_path: Path) -> None:
    """A short headless run in rps's simulator, in a fresh interpreter that cannot import
    formation_env (as on the Robotarium): no violation, the robots move."""
    folder, config = export.export_experiment("Ellipse5-v2", "reference", 6, tmp_path / "exp")
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONNOUSERSITE="1")
    probe = (
        "import sys, runpy, importlib.abc\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in ('formation_env', 'numba', 'torch'):\n"
        "            raise ImportError('not on the Robotarium: ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "sys.argv = ['main.py', '--headless', '--log', 'run.npz', '--iterations', '150']\n"
        "runpy.run_path('main.py', run_name='__main__')\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe], cwd=folder, env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert "No errors in your simulation" in proc.stdout, proc.stdout
    with np.load(folder / "run.npz", allow_pickle=False) as data:
        poses = data["poses"]
        assert json.loads(str(data["errors_json"])) == {}
    assert poses.shape == (150, 3, 6)
    assert np.linalg.norm(poses[-1, :2] - poses[0, :2], axis=0).max() > 0.05


@needs_rps
@pytest.mark.robotarium
def test_check_reports_rps_counts(tmp_path: Path) -> None:
    folder, config = export.export_experiment("Star6-v2", "reference", 6, tmp_path / "exp")
    report = export.check_experiment(folder, config, iterations=120)
    assert report["iterations"] == 120
    assert report["collisions"] == report["boundary"] == report["actuator"] == 0
    assert report["formed_final"] is False  # 4 s is too short to form
    assert "DEBUG OUTPUT" in report["rps_output"]


def test_check_without_rps_is_one_line_with_the_hint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    real = importlib.util.find_spec

    def no_rps(name: str, *args: object, **kwargs: object) -> object:
        return None if name in ("rps", "cvxopt") else real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", no_rps)
    rc = main(["robotarium", "--task", "Star6-v2", "--out", str(tmp_path / "exp"), "--check"])
    _one_line_error(capsys, rc, ".[robotarium]")
    assert not (tmp_path / "exp").exists()  # refused before the export
