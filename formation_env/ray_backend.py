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

Where it listens: an embedded Ray (no address) binds every process to the loopback address
127.0.0.1, so nothing of it is reachable from another machine; joining a cluster uses the
addresses the cluster's nodes declared (:func:`init_ray` explains what Ray does with a
loopback address and why the package steps in there).

Ray is an optional extra (``pip install -e ".[rllib]"`` in the repository checkout); this
module imports it only when a function needs it, and says what to install when it is missing.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

__all__ = [
    "LOOPBACK",
    "RAY_HINT",
    "SETUP_HOOK",
    "import_ray",
    "init_ray",
    "is_loopback_address",
    "split_evenly",
    "ray_map",
]

#: what to install when Ray is missing
RAY_HINT = 'pip install -e ".[rllib]" in the repository checkout'
#: run in every Ray worker process at start-up: registers the package's env ids
SETUP_HOOK = "formation_env.registration.register_envs"
#: the address an embedded Ray binds to (and that Ray leaves alone only when it is exactly this)
LOOPBACK = "127.0.0.1"
_LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1", "[::1]"})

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


def is_loopback_address(address: str | None) -> bool:
    """Whether ``address`` (``HOST:PORT``, ``[::1]:PORT``) names this machine's loopback.

    ``None`` and ``"auto"`` are not addresses (``"auto"`` is whatever ``ray start`` recorded
    on this machine), nor is a ``ray://`` Ray Client address, so they give ``False``.
    """
    if not address or address == "auto" or "://" in address:
        return False
    host = address.rsplit(":", 1)[0] if address.count(":") == 1 or "]" in address else address
    return host.strip() in _LOOPBACK_HOSTS


@contextlib.contextmanager
def _loopback_kept() -> Iterator[None]:
    """Keep Ray from replacing 127.0.0.1 by this machine's outward address while it starts.

    Why: on Linux, Ray (2.54-2.61) treats ``127.0.0.1`` given as a node address or as a
    cluster address as "this machine" and replaces it by the address it would reach the
    internet from (``resolve_ip_for_localhost``); a node on that address has its GCS and
    raylet listen on every interface. Only a node whose address is exactly 127.0.0.1
    listens on loopback alone. Ray's own switch for that is its single-machine mode (the
    one macOS and Windows run in, ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``), read from
    ``ray._private.ray_constants.ENABLE_RAY_CLUSTER`` when an address is resolved; it is
    turned off for the duration of ``ray.init`` in this process only, and put back after.
    """
    try:
        constants = importlib.import_module("ray._private.ray_constants")
    except ImportError:  # a Ray that moved its constants: its own default applies
        yield
        return
    previous = getattr(constants, "ENABLE_RAY_CLUSTER", None)
    if previous is None:
        yield
        return
    constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        constants.ENABLE_RAY_CLUSTER = previous


def init_ray(address: str | None = None, num_cpus: int | None = None) -> Any:
    """Start an embedded Ray on this machine, or join a cluster; no-op when already started.

    The embedded Ray binds every process (GCS, raylet, workers, agents) to 127.0.0.1: it
    serves this process only, and nothing of it should be reachable from the network.
    Joining uses the address given; a loopback one (``127.0.0.1:6379``, the head of a
    one-machine cluster started with ``--node-ip-address 127.0.0.1``) is kept as it is,
    where Ray would otherwise replace it by this machine's outward address, on which such
    a head does not listen (see :func:`_loopback_kept`).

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
    keep = contextlib.nullcontext()
    if address is None:
        kwargs["num_cpus"] = num_cpus
        kwargs["_node_ip_address"] = LOOPBACK
        keep = _loopback_kept()
    elif address == "auto" or is_loopback_address(address):
        keep = _loopback_kept()  # what "auto" names is on this machine
    with keep:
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
