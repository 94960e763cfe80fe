"""Ray as a backend: start or join a cluster, and fan independent work out over Ray tasks.

Why Ray and not a process pool of our own: the same call runs embedded on this machine
(``ray.init()`` starts a local Ray with nothing to set up) or on a cluster of any size
(``address="auto"`` joins the one that ``ray start --head`` started), and Ray ships the
package's code and the task arguments to the workers.

Every worker process of a Ray started here registers the package's Gymnasium and PettingZoo
ids at start-up, through Ray's ``worker_process_setup_hook`` (the standard hook for that), so
``gymnasium.make("formation_env/Ellipse5-v0")`` works inside any Ray task or RLlib env runner.
On a cluster that the driver joins, the same hook is set in the job's runtime environment.

Results are gathered in submission order, and each chunk of work gets exactly the inputs it
would get in a local run (seeds, or start positions drawn by the driver), so a Ray run gives
the same numbers as a local run.

Ray is an optional extra (``pip install -e ".[rllib]"`` in the repository checkout); this
module imports it only when a function needs it, and says what to install when it is missing.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

__all__ = ["RAY_HINT", "SETUP_HOOK", "import_ray", "init_ray", "split_evenly", "ray_map"]

#: what to install when Ray is missing
RAY_HINT = 'pip install -e ".[rllib]" in the repository checkout'
#: run in every Ray worker process at start-up: registers the package's env ids
SETUP_HOOK = "formation_env.registration.register_envs"

T = TypeVar("T")
R = TypeVar("R")


def import_ray() -> Any:
    """The ``ray`` module, or an ImportError that names the extra to install.

    Raises:
        ImportError: Ray is not installed (one line, with the install command).
    """
    try:
        import ray
    except ImportError as exc:
        raise ImportError(f"the Ray backend needs Ray: {RAY_HINT} ({exc})") from None
    if not callable(getattr(ray, "init", None)):  # e.g. Ray's temp folder "ray" in the cwd
        raise ImportError(
            f"the Ray backend needs Ray: {RAY_HINT} ('import ray' found a folder named ray, "
            "not the package)"
        )
    return ray


def init_ray(address: str | None = None, num_cpus: int | None = None) -> Any:
    """Start an embedded Ray on this machine, or join a cluster; no-op when already started.

    Args:
        address: ``None`` starts Ray here (nothing to set up beforehand); ``"auto"`` joins
            the cluster that ``ray start --head`` started on this machine; ``"HOST:PORT"``
            (or ``ray://HOST:PORT``) joins a remote one.
        num_cpus: CPUs the embedded Ray may use (default: all); ignored when joining a
            cluster, whose nodes declared their own.

    Returns:
        The ``ray`` module.

    Raises:
        ImportError: Ray is not installed.
        ValueError: ``num_cpus`` below 1.
    """
    ray = import_ray()
    if num_cpus is not None and (isinstance(num_cpus, bool) or int(num_cpus) < 1):
        raise ValueError(f"num_cpus must be an integer >= 1, got {num_cpus!r}")
    if ray.is_initialized():
        return ray
    kwargs: dict[str, Any] = {
        "runtime_env": {"worker_process_setup_hook": SETUP_HOOK},
        "include_dashboard": False,
        "logging_level": logging.WARNING,
    }
    if address is None:
        kwargs["num_cpus"] = num_cpus
    ray.init(address=address, **kwargs)
    return ray


def split_evenly(items: Sequence[T], parts: int) -> list[list[T]]:
    """Split ``items`` into at most ``parts`` contiguous chunks whose sizes differ by <= 1.

    Contiguous, so that concatenating the chunks' results in order restores the input order.

    Raises:
        ValueError: ``parts`` below 1.
    """
    if isinstance(parts, bool) or int(parts) != parts or parts < 1:
        raise ValueError(f"the number of parts must be an integer >= 1, got {parts!r}")
    n = len(items)
    k = min(int(parts), n)
    out: list[list[T]] = []
    start = 0
    for i in range(k):
        stop = start + n // k + (1 if i < n % k else 0)
        out.append(list(items[start:stop]))
        start = stop
    return out


def ray_map(
    fn: Callable[..., R],
    chunks: Sequence[Any],
    *,
    address: str | None = None,
    num_cpus: int | None = None,
    **shared: Any,
) -> list[R]:
    """``[fn(chunk, **shared) for chunk in chunks]``, each call a Ray task, results in order.

    Args:
        fn: a module-level function (Ray pickles it by reference, so workers import it).
        chunks: the first argument of each call.
        address: see :func:`init_ray`.
        num_cpus: see :func:`init_ray`.
        **shared: keyword arguments of every call (put into Ray's object store once).

    Returns:
        The results in the order of ``chunks``.
    """
    ray = init_ray(address, num_cpus)
    remote = ray.remote(num_cpus=1)(fn)
    refs = {k: ray.put(v) for k, v in shared.items()}
    futures = [remote.remote(chunk, **refs) for chunk in chunks]
    return list(ray.get(futures))
