"""The determinism promise of ``docs/determinism.md``, tested where it is made.

* One machine and software stack: the same seed gives the same episode records, bit for bit,
  at any batch size and any thread count, for the simulator, the analytic policies and the
  learned ones.
* Another CPU: the simulator and the analytic policies agree within ``ANALYTIC_RTOL``;
  learned policies give the same success flags and metrics within ``LEARNED_RTOL`` /
  ``LEARNED_ATOL`` (``tests/reproducibility.py``; their float32 GEMMs differ in the last bit
  across CPUs, and a closed loop can amplify a last bit that tips an action's clipping).

"Another CPU" is emulated in a subprocess: numpy with every SIMD dispatch target switched off
(``NPY_DISABLE_CPU_FEATURES``), MKL in its CPU-independent mode (``MKL_CBWR=COMPATIBLE``,
another GEMM kernel, whose last bits differ), torch's ATen at its ``default`` capability
(scalar elementwise kernels) and one thread. Numba's kernels are left as they are: they
compile for the host, but without fast-math only the explicit FMAs of
``formation_env._fma`` fuse, and those round once on every CPU.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from reproducibility import (
    ANALYTIC_ATOL,
    ANALYTIC_RTOL,
    LEARNED_ATOL,
    LEARNED_RTOL,
    assert_records_close,
)

from formation_env.baselines import evaluate

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINTS = ROOT / "training" / "checkpoints"
_SCRIPT = """
import json, sys
from formation_env.baselines import evaluate
specs, task, seeds, cycles = json.loads(sys.argv[1])
out = {s: evaluate(s, task, seeds, max_cycles=cycles, backend="batch").episodes for s in specs}
print(json.dumps(out))
"""


def _ppo(name: str) -> str:
    return f"ppo:{CHECKPOINTS / (name + '.zip')}"


def _records_in_subprocess(env: dict[str, str], specs, task, seeds, cycles) -> dict:
    full = {k: v for k, v in os.environ.items() if k not in env} | env
    args = json.dumps([specs, task, seeds, cycles])
    done = subprocess.run(
        [sys.executable, "-c", _SCRIPT, args],
        env=full, capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def _another_cpu() -> dict[str, str]:
    """Environment variables that make this machine compute like another x86-64 CPU."""
    from numpy._core import _multiarray_umath as umath

    dispatch = [f for f in umath.__cpu_dispatch__ if umath.__cpu_features__.get(f)]
    return {
        "NPY_DISABLE_CPU_FEATURES": " ".join(dispatch),
        "MKL_CBWR": "COMPATIBLE",
        "ATEN_CPU_CAPABILITY": "default",
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
    }


def test_a_learned_action_does_not_depend_on_the_batch() -> None:
    """One swarm alone and the same swarm among 40 get the same actions, bit for bit."""
    pytest.importorskip("stable_baselines3")
    from formation_env.training.policy import PPOPolicy

    policy = PPOPolicy(CHECKPOINTS / "star6_v1.zip")
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(40, 6, policy.obs_dim)).astype(np.float32)
    together = policy.act_batch(obs)
    for b in (0, 17, 39):
        np.testing.assert_array_equal(policy.act_batch(obs[b : b + 1]), together[b : b + 1])
    np.testing.assert_array_equal(policy.act_batch(obs[5, 2]), together[5, 2])  # one robot


def test_a_learned_policy_gives_the_same_records_batched_and_per_env() -> None:
    pytest.importorskip("stable_baselines3")
    spec = _ppo("ellipse5_v1")
    batch = evaluate(spec, "ellipse5_v1", [0, 1], max_cycles=120, backend="batch")
    env = evaluate(spec, "ellipse5_v1", [0, 1], max_cycles=120, backend="env")
    assert batch.episodes == env.episodes


@pytest.mark.slow
def test_one_and_two_threads_give_the_same_records() -> None:
    """torch's and numba's thread counts change no bit of an episode (numba's threaded step
    itself is tested in ``test_fused_threads.py``)."""
    pytest.importorskip("stable_baselines3")
    specs, seeds = ["robust", _ppo("star6_v1")], [0, 1, 2]
    runs = [
        _records_in_subprocess(
            {"OMP_NUM_THREADS": str(t), "MKL_NUM_THREADS": str(t), "NUMBA_NUM_THREADS": str(t)},
            specs,
            "star6_v1",
            seeds,
            150,
        )  # fmt: skip
        for t in (1, 2)
    ]
    assert runs[0] == runs[1]


@pytest.mark.slow
def test_another_cpu_agrees_within_the_stated_tolerances() -> None:
    pytest.importorskip("stable_baselines3")
    seeds, cycles = [0, 1, 2, 3], 400
    cases = {  # task: (specs, rtol, atol)
        "star6_v1": (["robust", "analytic", "random"], ANALYTIC_RTOL, ANALYTIC_ATOL),
        "ellipse5_v1": ([_ppo("ellipse5_v1")], LEARNED_RTOL, LEARNED_ATOL),
        "ellipse5": ([_ppo("ellipse5")], LEARNED_RTOL, LEARNED_ATOL),
    }
    for task, (specs, rtol, atol) in cases.items():
        there = _records_in_subprocess(_another_cpu(), specs, task, seeds, cycles)
        for spec in specs:
            here = evaluate(spec, task, seeds, max_cycles=cycles, backend="batch").episodes
            assert_records_close(here, there[spec], rtol=rtol, atol=atol)
