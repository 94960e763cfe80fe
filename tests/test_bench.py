"""The benchmark harness (not the speed: targets live in `benchmarks/`, not in tests)."""

from __future__ import annotations

import gc

from benchmarks.bench_envs import _interleaved, _ours_parallel, _ours_vector, format_table


def test_timing_rounds_pause_and_restore_the_collector() -> None:
    seen: dict[str, list[bool]] = {"a": [], "b": []}

    def maker(name):
        def step() -> None:
            seen[name].append(gc.isenabled())

        return lambda: step

    assert gc.isenabled()
    t = _interleaved({"a": maker("a"), "b": maker("b")}, rounds=3, steps=4)
    assert gc.isenabled()
    assert set(t) == {"a", "b"} and all(v > 0 for v in t.values())
    for states in seen.values():
        # warm-up (2 calls), then per round one untimed call and 4 timed ones, the timed
        # ones with the collector paused
        assert len(states) == 2 + 3 * 5
        rounds = [states[2 + 5 * r : 7 + 5 * r] for r in range(3)]
        assert all(r == [True, False, False, False, False] for r in rounds)


def test_our_step_functions_run() -> None:
    _ours_vector(3, 5)()
    _ours_parallel(4)()


def test_table_reports_ratios_and_missing_peers() -> None:
    res = {
        "notes": ["vmas not installed: case 2 has no peer (pip install vmas)"],
        "parallel6": {"ours": 20_000.0, "mpe2": 1_000.0},
        "vector": [{"B": 4096, "N": 5, "ours": 3e6, "threads": {"ours": 2}}],
        "scaling": [
            {"N": 10, "vector_s": 1e-4, "parallel_s": 5e-5},
            {"N": 10_000, "vector_s": 4e-3, "parallel_s": 2e-2},
        ],  # fmt: skip
        "scaling_threads": 2,
        "ratio_10k_1k": 5.3,
        "rss_mb_10k": 195.0,
        "rss_mb_import": 38.0,
        "ip": {10_000: 3.3e7},
        "machine": {
            "cpus": 2,
            "numba_threads": 2,
            "python": "3",
            "numpy": "2",
            "numba": "0",
            "torch": "2",
            "vmas": None,
            "mpe2": "1",
        },  # fmt: skip
    }
    table = format_table(res)
    assert "20.00x" in table  # PettingZoo ratio
    assert "note: vmas not installed" in table
    assert "t(10,000)/t(1,000) = 5.30" in table
    assert "10,000 pts 33.0 M/s" in table
