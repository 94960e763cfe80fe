"""``njit_variant``: one body compiled serial and threaded, each with its own cache entry.

Numba names a cache entry after a function's qualified name and first line, and its index
key does not hold the ``parallel`` option. Two dispatchers of one function therefore share
an entry, and a fresh process can load the threaded machine code into the serial kernel.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

MODULE = textwrap.dedent(
    """
    import numba
    import numpy as np

    from formation_env._jit import njit_variant


    def body(out, nchunks):
        for ch in numba.prange(nchunks):
            out[ch] = ch * 2.0


    if VARIANTS:
        serial = njit_variant(body, parallel=False)
        threaded = njit_variant(body, parallel=True)
    else:  # the pitfall: the same function compiled twice
        serial = numba.njit(cache=True)(body)
        threaded = numba.njit(cache=True, parallel=True)(body)
    """
)

# each script prints whether threaded code has run in its process: numba.threading_layer()
# raises ValueError until a threaded kernel has launched its threads
LAYER = """
try:
    numba.threading_layer()
    print("threaded code ran")
except ValueError:
    print("serial code only")
"""
# a fresh cache: the serial kernel compiles first, then the threaded one
FIRST = (
    """
import numba, numpy as np, variants
out = np.zeros(4)
variants.serial(out, 4)
variants.threaded(out, 4)
print(out.tolist(), sum(variants.threaded.stats.cache_hits.values()))
"""
    + LAYER
)
# a fresh process, both kernels in the cache: only the serial one runs
SECOND = (
    """
import numba, numpy as np, variants
out = np.zeros(4)
variants.serial(out, 4)
print(out.tolist(), sum(variants.serial.stats.cache_hits.values()))
"""
    + LAYER
)


def _run(tmp_path: Path, variants: bool, code: str) -> list[str]:
    (tmp_path / "variants.py").write_text(f"VARIANTS = {variants}\n" + MODULE)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()


def test_serial_and_threaded_variants_keep_their_own_cache_entries(tmp_path: Path) -> None:
    first = _run(tmp_path, True, FIRST)
    assert first == ["[0.0, 2.0, 4.0, 6.0] 0", "threaded code ran"]  # compiled, not loaded
    second = _run(tmp_path, True, SECOND)
    assert second == ["[0.0, 2.0, 4.0, 6.0] 1", "serial code only"]  # loaded: its own entry


def test_the_same_function_compiled_twice_shares_one_cache_entry(tmp_path: Path) -> None:
    """Shows that the check above can fail: with numba's own naming, the threaded kernel
    finds the serial one's entry and runs serial code."""
    first = _run(tmp_path, False, FIRST)
    assert first == ["[0.0, 2.0, 4.0, 6.0] 1", "serial code only"]
