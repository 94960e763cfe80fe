"""When a Ray run is too small to pay: the measured break-even of the Ray backends.

Why: ``evaluate --backend ray`` and ``basin --backend ray`` give the local results bit for
bit, but Ray costs a start (seconds), worker processes that load the kernels, and the
transfer of every chunk's results; below some work size the local run is faster. The
command line says so in one line (a note, not an error), with the numbers below.

How they were measured: ``nice -n 10 python -m benchmarks.bench_ray_breakeven --seeds
16,64,256,1024,2048 --starts 1000,4000,16000 --rounds 3`` in the rllib extra's venv
(Ray 2.61.0, embedded on 2 CPUs) on the 2-core x86-64 development VM while another
training job shared its cores; the local and the Ray run of each size alternated in
every round, medians of 3 rounds (docs/cluster.md has the table with the spreads, and
docs/data/ray_breakeven.json every time measured).
Evaluation: the reference policy on Star6-v2 (700 steps); basin: the paper's law on the
star for 20 s (400 steps). On another machine, or on a cluster, the numbers differ: rerun
the benchmark there.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["BreakEven", "BREAK_EVEN", "MEASURED_CPUS", "break_even", "ray_note"]

#: CPUs of the Ray that the break-even was measured with
MEASURED_CPUS = 2


@dataclass(frozen=True)
class BreakEven:
    """The work above which a Ray run beat the local one (``None``: it did not, up to
    ``measured_up_to``), for a Ray the command starts (``with_start``) and for one already
    running (``running``: a cluster joined with ``--address``).

    Attributes:
        unit: what one unit of work is (``episode-steps``, ``start-steps``).
        with_start: break-even when the command starts Ray itself.
        running: break-even when Ray runs already (no start, warm workers).
        measured_up_to: the largest work measured.
    """

    unit: str
    with_start: float | None
    running: float | None
    measured_up_to: int


#: per command; see the module docstring for how and where they were measured
BREAK_EVEN: dict[str, BreakEven] = {
    # Ray won at 2,048 seeds only (216 s local, 167 s Ray, medians; 2 of 3 rounds), lost at
    # 1,024 (42 s, 58 s): the break-even is interpolated between the two
    "evaluate": BreakEven("episode-steps", 1_260_000.0, 1_060_000.0, 2048 * 700),
    # Ray did not win at 16,000 starts (50 s local, 53 s Ray), the largest size measured
    "basin": BreakEven("start-steps", None, None, 16000 * 400),
}


def break_even(command: str) -> BreakEven:
    """The measured break-even of ``command`` (``"evaluate"`` or ``"basin"``).

    Raises:
        ValueError: another command.
    """
    if command not in BREAK_EVEN:
        raise ValueError(f"no break-even for command {command!r}; known: {sorted(BREAK_EVEN)}")
    return BREAK_EVEN[command]


def ray_note(command: str, work: int, described: str, *, joined: bool = False) -> str | None:
    """The one-line note for a Ray run of ``work`` units that is likely slower than local.

    Args:
        command: ``"evaluate"`` or ``"basin"``.
        work: the run's size (episode-steps, start-steps).
        described: how the size came about, e.g. ``"256 seeds x 700 steps"``.
        joined: the run joins a running cluster (``--address``), so no Ray start is paid.

    Returns:
        The note, or ``None`` where Ray is likely faster or nothing was measured that large.

    Raises:
        ValueError: an unknown command, or ``work`` below 0.
    """
    be = break_even(command)
    if isinstance(work, bool) or int(work) != work or work < 0:
        raise ValueError(f"work must be an integer >= 0, got {work!r}")
    threshold = be.running if joined else be.with_start
    head = f"note: {described} = {int(work):,} {be.unit}"
    how = "Ray already running" if joined else "Ray's start included"
    if threshold is None:
        if work > be.measured_up_to:
            return None
        return (
            f"{head}: Ray did not beat the local run on {MEASURED_CPUS} CPUs at any size "
            f"measured (up to {be.measured_up_to:,} {be.unit}, {how}); the local backend is "
            "likely faster"
        )
    if work >= threshold:
        return None
    return (
        f"{head} is below the ~{threshold:,.0f} where Ray beats the local run on "
        f"{MEASURED_CPUS} CPUs ({how}); the local backend is likely faster"
    )
