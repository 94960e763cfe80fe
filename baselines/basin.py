"""Basin of attraction of the phase-1 law: from where does a robot reach the curve?

The printed law (eq. (25)) follows the IP potential, which can have local extrema off the
curve where the flow stops (errata: 37-90 % success on hard shapes). This study samples
``starts`` uniformly random positions in the arena ``center ± 3·shape.size`` (a square),
runs one point-particle robot from each (no neighbours, so each start is its own swarm:
``(B, N) = (starts, 1)``, all in one batched simulation via
:func:`formation_env.baselines.paper.simulate`) and reports the fraction that comes within
``tol = 0.02`` of the curve within ``t_max = 20 s``. Failures are drawn on a map.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env.baselines.paper import simulate
from formation_env.control import ControllerParams
from formation_env.dynamics import DEFAULT_DT

__all__ = [
    "ARENA_FACTOR",
    "BasinResult",
    "basin_study",
    "sample_starts",
    "plot_basin",
]

#: the arena is the square ``center ± ARENA_FACTOR · shape.size``
ARENA_FACTOR: float = 3.0


@dataclass
class BasinResult:
    """Outcome of a basin study.

    Attributes:
        shape_name: the shape's name.
        law: ``"paper"`` or ``"robust"``.
        starts: ``(S, 2)`` start positions.
        success: ``(S,)`` reached the curve within ``t_max``.
        reach_time: ``(S,)`` seconds to reach it (inf if never).
        fallback: ``(S,)`` the robust law latched its closest-point fallback.
        tol: success distance.
        t_max: time budget.
        seed: seed of the starts.
        steps: time steps simulated (the run stops once every start has arrived).
    """

    shape_name: str
    law: str
    starts: NDArray[np.float64]
    success: NDArray[np.bool_]
    reach_time: NDArray[np.float64]
    fallback: NDArray[np.bool_]
    tol: float
    t_max: float
    seed: int | None
    steps: int = 0

    @property
    def success_rate(self) -> float:
        """Fraction of starts that reached the curve."""
        return float(self.success.mean())

    def summary(self, max_failures: int = 50) -> dict[str, Any]:
        """JSON-ready summary: shape, law, starts, success_rate, and more."""
        fails = self.starts[~self.success]
        times = self.reach_time[self.success]
        return {
            "shape": self.shape_name,
            "law": self.law,
            "starts": int(self.starts.shape[0]),
            "success_rate": self.success_rate,
            "n_failed": int((~self.success).sum()),
            "tol": self.tol,
            "t_max": self.t_max,
            "seed": self.seed,
            "median_reach_time": float(np.median(times)) if times.size else None,
            "max_reach_time": float(times.max()) if times.size else None,
            "fallback_fraction": float(self.fallback.mean()),
            "failures": fails[:max_failures].round(4).tolist(),
        }


def sample_starts(shape: Any, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """``n`` uniformly random starts in the square ``center ± 3·size``, ``(n, 2)``."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator")
    if int(n) != n or n < 1:
        raise ValueError(f"the number of starts must be an integer >= 1, got {n!r}")
    half = ARENA_FACTOR * float(shape.size)
    c = np.asarray(shape.center, dtype=np.float64)
    return c + rng.uniform(-half, half, size=(int(n), 2))


def basin_study(
    shape: Any,
    law: str = "paper",
    starts: int | NDArray[np.float64] = 2000,
    rng: np.random.Generator | None = None,
    t_max: float = 20.0,
    tol: float = 0.02,
    dt: float = DEFAULT_DT,
    params: ControllerParams | None = None,
    progress: bool = False,
    seed: int | None = None,
    min_steps: int = 0,
) -> BasinResult:
    """Run the basin study for one shape and one phase-1 law.

    Args:
        shape: the formation shape.
        law: ``"paper"`` (eq. (25)) or ``"robust"``.
        starts: number of random starts, or the starts themselves ``(S, 2)``.
        rng: generator for the random starts (required when ``starts`` is a number).
        t_max: time budget in seconds.
        tol: success distance to the curve.
        dt: control period.
        params: base controller parameters (``phase1_law`` is overridden by ``law``).
        progress: tqdm bar over time steps.
        seed: recorded in the result only (for the report).
        min_steps: simulate at least this many steps even when every start has arrived
            (a chunk of a distributed study runs as long as the whole study would, so that
            the robust law's fallback flags match the local run's).

    Returns:
        A :class:`BasinResult`.
    """
    if law not in ("paper", "robust"):
        raise ValueError(f"unknown law {law!r}; use 'paper' or 'robust'")
    if not math.isfinite(tol) or tol <= 0:
        raise ValueError(f"tol must be positive, got {tol!r}")
    if isinstance(min_steps, bool) or int(min_steps) != min_steps or min_steps < 0:
        raise ValueError(f"min_steps must be an integer >= 0, got {min_steps!r}")
    if isinstance(starts, int | np.integer):
        if rng is None:
            raise ValueError("a number of starts needs an rng (numpy.random.Generator)")
        xy = sample_starts(shape, int(starts), rng)
    else:
        xy = np.asarray(starts, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 1:
            raise ValueError(f"starts must be (S, 2), got {xy.shape}")
        if not np.all(np.isfinite(xy)):
            raise ValueError("starts contain NaN or inf")
    base = ControllerParams() if params is None else params
    p = base.replace(phase1_law=law)
    S = xy.shape[0]
    reached = np.zeros(S, dtype=bool)
    reach_time = np.full(S, np.inf)
    # the start itself may already be on the curve
    _, d0 = shape.closest(xy)
    reached |= d0 <= tol
    reach_time[reached] = 0.0

    def stop_when(step: int, poses: NDArray[np.float64], state: Any) -> bool:
        todo = ~reached
        if np.any(todo):
            _, d = shape.closest(poses[todo, 0, :2])
            hit = np.nonzero(todo)[0][d <= tol]
            reached[hit] = True
            reach_time[hit] = step * dt
        return bool(reached.all()) and step >= min_steps

    res = simulate(shape, p, xy[:, None, :], t_max, dt, progress=progress, stop_when=stop_when)
    return BasinResult(
        shape_name=str(getattr(shape, "name", "shape")),
        law=law,
        starts=xy,
        success=reached.copy(),
        reach_time=reach_time,
        fallback=res.fallback[-1, :, 0] | res.fallback.any(axis=0)[:, 0],
        tol=tol,
        t_max=t_max,
        seed=seed,
        steps=int(res.fallback.shape[0] - 1),
    )


def plot_basin(result: BasinResult, shape: Any, path: str) -> None:
    """Map of the starts: successes (small grey dots) and failures (red crosses).

    Args:
        result: the study.
        shape: its shape (the curve is drawn).
        path: output png.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = shape.sample(512)
    curve = np.vstack([curve, curve[:1]])
    fig, ax = plt.subplots(figsize=(5.6, 5.2))
    ok = result.success
    ax.scatter(*result.starts[ok].T, s=3, color="0.7", label=f"reached ({ok.sum()})")
    ax.scatter(
        *result.starts[~ok].T, s=14, marker="x", color="red", label=f"failed ({(~ok).sum()})"
    )
    ax.plot(curve[:, 0], curve[:, 1], "k-", lw=1.2)
    ax.set_aspect("equal")
    ax.set_title(
        f"basin: {result.shape_name}, law={result.law}: {100 * result.success_rate:.2f} % "
        f"of {result.starts.shape[0]} reach ≤ {result.tol} in {result.t_max:g} s",
        fontsize=9,
    )
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
