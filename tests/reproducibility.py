"""The tolerances of the cross-machine half of the determinism promise (docs/determinism.md).

On one machine and software stack, records are compared for equality. Against records made
on another CPU (a stored snapshot, or an emulated CPU in a subprocess) they are compared
within these bounds, which ``tests/test_determinism.py`` measures and holds.
"""

from __future__ import annotations

from typing import Any

import pytest

__all__ = ["ANALYTIC_RTOL", "ANALYTIC_ATOL", "LEARNED_RTOL", "LEARNED_ATOL", "assert_records_close"]

#: the simulator and the analytic policies (measured across CPUs: at most 1.3e-13 relative)
ANALYTIC_RTOL = 1e-9
ANALYTIC_ATOL = 1e-12
#: a learned policy: its float32 GEMMs differ in the last bit across CPUs, and a closed loop
#: can amplify a last bit that tips an action over its clipping bound (measured: at most
#: 7.7e-2 relative on one small final distance in one episode of eight, 3e-6 elsewhere)
LEARNED_RTOL = 0.15
LEARNED_ATOL = 1e-4


def assert_records_close(
    want: list[dict[str, Any]],
    got: list[dict[str, Any]],
    *,
    rtol: float,
    atol: float,
    renamed: dict[str, str] | None = None,
) -> None:
    """Episode records equal in every flag and count, and within the bounds in every float.

    Args:
        want: the reference records.
        got: the records to check, in the same order.
        rtol: relative bound on float fields.
        atol: absolute bound on float fields.
        renamed: ``{old key: new key}`` for reference records written before a rename.
    """
    renamed = renamed or {}
    assert len(want) == len(got)
    for w, g in zip(want, got):
        for key, value in w.items():
            new = g[renamed.get(key, key)]
            if isinstance(value, float) and isinstance(new, float):
                assert new == pytest.approx(value, rel=rtol, abs=atol), (w.get("seed"), key)
            else:
                assert new == value, (w.get("seed"), key, new, value)
