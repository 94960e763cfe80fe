"""Cold start: import -> env construction -> reset -> first step, with an empty numba cache.

Run: ``python -m benchmarks.bench_coldstart``. Each measurement is a fresh process with
``NUMBA_CACHE_DIR`` pointing at an empty directory (cold: every kernel compiles), then a
second process on the same directory (warm: every kernel loads from the cache).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from typing import Any

__all__ = ["main", "run_benchmark"]

_CHILD = textwrap.dedent(
    """
    import json, time, resource
    t0 = time.perf_counter()
    import numpy as np
    import formation_env
    t1 = time.perf_counter()
    env = formation_env.parallel_env({kwargs})
    t2 = time.perf_counter()
    env.reset(seed=0)
    t3 = time.perf_counter()
    env.step({{a: np.zeros(2, np.float32) for a in env.agents}})
    t4 = time.perf_counter()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({{"import": t1 - t0, "construct": t2 - t1, "reset": t3 - t2,
                      "first_step": t4 - t3, "total": t4 - t0, "peak_mb": peak}}))
    """
)


def _child(cache_dir: str, kwargs: str) -> dict[str, float]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run(
        [sys.executable, "-c", _CHILD.format(kwargs=kwargs)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def run_benchmark(kwargs: str = "") -> dict[str, Any]:
    """Cold and warm timings (seconds) of one ``parallel_env(kwargs)`` process each."""
    with tempfile.TemporaryDirectory(prefix="formation_env_cold_") as cache:
        cold = _child(cache, kwargs)
        warm = _child(cache, kwargs)
    return {"kwargs": kwargs or "(defaults: star, N = 6)", "cold": cold, "warm": warm}


def main(argv: list[str] | None = None) -> int:
    """Print the cold and warm import-to-first-step times."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kwargs", default="", help="parallel_env keyword arguments")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    res = run_benchmark(args.kwargs)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"parallel_env({res['kwargs']})")
    print(f"{'':6s} {'import':>7s} {'construct':>9s} {'reset':>7s} {'1st step':>8s} "
          f"{'total':>7s} {'peak MB':>8s}")  # fmt: skip
    for side in ("cold", "warm"):
        r = res[side]
        print(f"{side:6s} {r['import']:7.2f} {r['construct']:9.2f} {r['reset']:7.2f} "
              f"{r['first_step']:8.2f} {r['total']:7.2f} {r['peak_mb']:8.0f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
