"""The numba cache and threading guards, each in a subprocess on a copy of the package.

A small probe module is added to the copy: a cached kernel that inlines
``angles.py::mod_2pi`` (through ``shapes/kernels.py``) from another module, exactly as the
fused step does, but cheap to compile.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import formation_env

PROBE = textwrap.dedent(
    """
    import numba
    from formation_env.shapes.kernels import mod_2pi

    @numba.njit(cache=True)
    def probe(x):
        return mod_2pi(x)
    """
)
RUN_PROBE = "from formation_env._probe import probe; print(repr(probe(1.0)))"


def _copy_package(tmp_path: Path) -> Path:
    root = tmp_path / "pkg"
    src = Path(formation_env.__file__).parent
    shutil.copytree(src, root / "formation_env", ignore=shutil.ignore_patterns("__pycache__"))
    (root / "formation_env" / "_probe.py").write_text(PROBE)
    return root


def _run(
    root: Path, code: str, env_extra: dict[str, str], prefix: tuple[str, ...] = ()
) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_") and k != "PYTHONPATH"}
    env.update({"PYTHONPATH": str(root), **env_extra})
    return subprocess.run(
        [*prefix, sys.executable, "-c", code],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        cwd=str(root),
    )


def _edit_mod_2pi(root: Path) -> None:
    path = root / "formation_env" / "angles.py"
    path.chmod(path.stat().st_mode | stat.S_IWUSR)
    text = path.read_text()
    old = "    if 0.0 < x < _TWO_PI:\n        return x\n"
    assert old in text
    path.write_text(text.replace(old, "    if 0.0 < x < _TWO_PI:\n        return x + 10.0\n"))


def test_edit_of_an_inlined_function_invalidates_numba_cache_dir(tmp_path: Path) -> None:
    root = _copy_package(tmp_path)
    cache = tmp_path / "cache"
    env = {"NUMBA_CACHE_DIR": str(cache)}
    first = _run(root, RUN_PROBE, env)
    assert first.returncode == 0, first.stderr
    assert first.stdout.strip() == "1.0"
    assert list(cache.rglob("*probe*.nbi")), "the probe was not cached in NUMBA_CACHE_DIR"
    _edit_mod_2pi(root)  # the probe's own file is unchanged
    second = _run(root, RUN_PROBE, env)
    assert second.returncode == 0, second.stderr
    assert second.stdout.strip() == "11.0"  # recompiled, not the old machine code


def _without_dac_override() -> tuple[str, ...]:
    """A command prefix under which root obeys file permissions (empty for other users)."""
    if os.geteuid() != 0:
        return ()
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv: cannot make a directory read-only")
    caps = "-dac_override,-dac_read_search,-fowner"
    return (setpriv, f"--inh-caps={caps}", f"--bounding-set={caps}")


def test_edit_of_an_inlined_function_invalidates_the_user_wide_cache(tmp_path: Path) -> None:
    root = _copy_package(tmp_path)
    _read_only(root)  # no __pycache__ next to the sources: numba's user-wide fallback
    home = tmp_path / "home"
    env = {"HOME": str(home), "XDG_CACHE_HOME": str(home / ".cache")}
    prefix = _without_dac_override()
    first = _run(root, RUN_PROBE, env, prefix)
    assert first.returncode == 0, first.stderr
    assert first.stdout.strip() == "1.0"
    assert list((home / ".cache").rglob("*probe*.nbi")), "not cached in the user-wide cache"
    assert not list(root.rglob("*.nbi"))
    _edit_mod_2pi(root)  # this process may write (the subprocess may not)
    second = _run(root, RUN_PROBE, env, prefix)
    assert second.returncode == 0, second.stderr
    assert second.stdout.strip() == "11.0"


def test_corrupted_cache_entries_are_dropped_and_recompiled(tmp_path: Path) -> None:
    root = _copy_package(tmp_path)
    cache = tmp_path / "cache"
    env = {"NUMBA_CACHE_DIR": str(cache)}
    assert _run(root, RUN_PROBE, env).returncode == 0
    (data,) = cache.rglob("*probe*.nbc")
    data.write_bytes(data.read_bytes()[:40])  # truncated data file
    out = _run(root, RUN_PROBE, env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "1.0"
    assert "corrupted numba cache entry" in out.stderr
    (index,) = cache.rglob("*probe*.nbi")
    index.write_bytes(b"\x80garbage, not a pickle")  # garbage index
    out = _run(root, RUN_PROBE, env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "1.0"
    again = _run(root, RUN_PROBE, env)  # the rewritten entry loads cleanly
    assert again.returncode == 0 and "corrupted" not in again.stderr, again.stderr


def _read_only(path: Path) -> None:
    for p in [path, *path.rglob("*")]:
        mode = p.stat().st_mode
        p.chmod(mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))


def test_read_only_install_and_home_compile_uncached_with_one_warning(tmp_path: Path) -> None:
    root = _copy_package(tmp_path)
    home = tmp_path / "home"
    home.mkdir()
    _read_only(root)
    _read_only(home)
    prefix = _without_dac_override()
    code = "import formation_env, warnings; " + RUN_PROBE
    env = {"HOME": str(home), "XDG_CACHE_HOME": str(home / ".cache")}
    out = _run(root, code, env, prefix)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "1.0"
    assert "cannot cache function" not in out.stderr
    assert out.stderr.count("no writable numba cache directory") == 1, out.stderr


#: run ``work(arg)`` in two threads under the workqueue layer; print the layer and errors
_TWO_THREADS = """
errors = []
def guarded(arg):
    try:
        work(arg)
    except Exception as exc:
        errors.append(exc)
threads = [threading.Thread(target=guarded, args=(a,)) for a in ARGS]
for t in threads:
    t.start()
for t in threads:
    t.join()
import numba
print(numba.threading_layer(), len(errors))
"""


def _run_two_threads(setup: str) -> None:
    """``setup`` defines ``work(arg)`` and ``ARGS`` (two arguments)."""
    code = "import threading\nimport numpy as np\n" + textwrap.dedent(setup) + _TWO_THREADS
    root = Path(formation_env.__file__).parent.parent
    out = _run(root, code, {"NUMBA_THREADING_LAYER": "workqueue", "NUMBA_NUM_THREADS": "2"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["workqueue", "0"]


def test_workqueue_layer_serialises_parallel_kernels_across_threads(tmp_path: Path) -> None:
    _run_two_threads(
        """
        from formation_env.shapes import get_shape
        shape = get_shape("circle")
        pts = np.random.default_rng(0).uniform(-2, 2, size=(40000, 2))
        ref = shape.ip(pts)
        def work(_):
            for _ in range(30):
                assert np.array_equal(shape.ip(pts), ref)
        ARGS = (0, 1)
        """
    )


@pytest.mark.slow
def test_workqueue_layer_two_threads_stepping_two_vector_envs() -> None:
    _run_two_threads(
        """
        from formation_env.envs.vector_env import FormationVectorEnv
        envs = [FormationVectorEnv(num_envs=512, n_robots=5) for _ in range(2)]
        for e in envs:
            e.reset(seed=0)
        def work(e):
            for _ in range(20):
                e.step(np.zeros((512, 10)))
        ARGS = envs
        """
    )


def test_every_cached_kernel_uses_the_package_locator() -> None:
    """The locator is installed before any kernel is decorated, whatever is imported first."""
    code = textwrap.dedent(
        """
        import importlib, pkgutil
        import formation_env
        assert "numba" not in __import__("sys").modules  # a bare import stays light
        bad, seen = [], 0
        for mod in ("dynamics", "angles", "neighbor_search", "neighbors", "core.assembly",
                    "core.reductions", "core.closest", "core.fast", "shapes.kernels",
                    "shapes._ip_unrolled"):
            m = importlib.import_module("formation_env." + mod)
            for name in dir(m):
                impl = getattr(getattr(getattr(m, name), "_cache", None), "_impl", None)
                if impl is not None:
                    seen += 1
                    if type(impl.locator).__name__ != "PackageCacheLocator":
                        bad.append(mod + "." + name)
        print(seen, bad)
        """
    )
    root = Path(formation_env.__file__).parent.parent
    out = _run(root, code, {})
    assert out.returncode == 0, out.stderr[-2000:]
    seen, bad = out.stdout.split(" ", 1)
    assert int(seen) > 10 and bad.strip() == "[]"
