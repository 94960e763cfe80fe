"""The note that a Ray run is too small to pay: the decision, its numbers, its wording.

No Ray needed: the decision is a function of the work size and the measured break-even
(:mod:`formation_env.ray_breakeven`); ``tests/test_ray_cli_note.py`` runs the commands.
"""

from __future__ import annotations

import pytest

from formation_env import ray_breakeven
from formation_env.ray_breakeven import BREAK_EVEN, BreakEven, break_even, ray_note


def _limit(be: BreakEven, joined: bool) -> float:
    """A work size at which the note is due to stop (the break-even, or past the range)."""
    threshold = be.running if joined else be.with_start
    return be.measured_up_to + 1 if threshold is None else threshold


@pytest.mark.parametrize("command", sorted(BREAK_EVEN))
@pytest.mark.parametrize("joined", [False, True])
def test_small_runs_get_the_note_large_ones_do_not(command, joined):
    be = break_even(command)
    small = ray_note(command, 10, "1 x 10", joined=joined)
    assert small is not None and small.startswith("note: 1 x 10 = 10 ")
    assert be.unit in small and "local backend is likely faster" in small
    assert "\n" not in small
    large = int(_limit(be, joined)) * 10
    assert ray_note(command, large, "big", joined=joined) is None


def test_the_note_names_the_work_and_the_break_even(monkeypatch):
    be = BreakEven("episode-steps", with_start=2_000_000.0, running=500_000.0, measured_up_to=10)
    monkeypatch.setitem(ray_breakeven.BREAK_EVEN, "evaluate", be)
    note = ray_note("evaluate", 179_200, "256 seeds x 700 steps")
    assert note == (
        "note: 256 seeds x 700 steps = 179,200 episode-steps is below the ~2,000,000 where "
        "Ray beats the local run on 2 CPUs (Ray's start included); the local backend is "
        "likely faster"
    )
    assert "~500,000" in ray_note("evaluate", 179_200, "x", joined=True)
    assert ray_note("evaluate", 600_000, "x", joined=True) is None
    assert ray_note("evaluate", 2_000_000, "x") is None


def test_a_break_even_never_reached_says_so(monkeypatch):
    be = BreakEven("start-steps", with_start=None, running=None, measured_up_to=6_400_000)
    monkeypatch.setitem(ray_breakeven.BREAK_EVEN, "basin", be)
    note = ray_note("basin", 800, "16 starts x 50 steps")
    assert "did not beat the local run on 2 CPUs at any size measured (up to 6,400,000 " in note
    assert ray_note("basin", 6_400_001, "x") is None  # beyond what was measured: no claim


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="'train'"):
        ray_note("train", 10, "x")
    with pytest.raises(ValueError, match="-1"):
        ray_note("evaluate", -1, "x")
    with pytest.raises(ValueError, match="True"):
        ray_note("evaluate", True, "x")


def test_the_commands_count_their_work():
    from formation_env.baselines.tasks import resolve_task
    from formation_env.cli.commands import basin, evaluate

    label, kwargs = resolve_task("Star6-v2")
    note = evaluate.ray_size_note([(label, kwargs, ["reference"])], 256, joined=False)
    assert note is None or note.startswith("note: 256 seeds x 700 steps = 179,200 episode-steps")
    two = evaluate.ray_size_note([(label, kwargs, ["reference", "paper"])] * 2, 4, joined=False)
    assert two.startswith("note: 2 policies x 2 tasks x 4 seeds x 700 steps = 11,200 ")
    e_label, e_kwargs = resolve_task("Ellipse5-v2")
    mixed = [(label, kwargs, ["reference"]), (e_label, e_kwargs, ["reference"])]
    assert evaluate.ray_size_note(mixed, 3, joined=False).startswith(
        "note: 3 seeds of 2 policy-task runs = "
    )
    assert basin.ray_size_note(16, 1.0, joined=False).startswith(
        "note: 16 starts x 20 steps = 320 start-steps"
    )
