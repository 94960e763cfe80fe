"""Checks shared by the Ray tests: equal results, where Ray's processes listen and run.

Imported by the Ray test modules only (Ray must be installed; psutil comes with Ray, in its
``thirdparty_files``, importable once ``ray`` is).
"""

from __future__ import annotations

import importlib
import os
from typing import Any

import numpy as np

__all__ = [
    "LOOPBACK_LISTEN",
    "same_results",
    "listening_sockets",
    "off_loopback",
    "env_runner_node_ids",
]

#: how a socket bound to 127.0.0.1 shows: IPv4, or IPv4-mapped on a dual-stack IPv6 socket
#: (what Ray's gRPC servers open); both accept loopback connections only
LOOPBACK_LISTEN = frozenset({"127.0.0.1", "::ffff:127.0.0.1"})


def same_results(a: dict[str, Any], b: dict[str, Any]) -> None:
    """Two ``compare`` results are the same, bit for bit (wall times aside)."""
    assert list(a) == list(b)
    for label in a:
        ra, rb = a[label], b[label]
        assert ra.seeds == rb.seeds
        assert ra.episodes == rb.episodes  # plain Python floats: == is bit equality
        np.testing.assert_equal(ra.summary, rb.summary)  # NaN (nothing formed) equals NaN
        assert ra.backend == rb.backend
        for key in ra.traces:
            np.testing.assert_array_equal(ra.traces[key], rb.traces[key])
        np.testing.assert_array_equal(ra.trajectory, rb.trajectory)


def listening_sockets() -> list[tuple[str, int, str, int]]:
    """(process name, pid, address, port) of every listening TCP socket of this process and
    its descendants: the Ray processes this test started (an embedded Ray's GCS, raylet,
    agents and workers, or a ``ray.cluster_utils.Cluster``'s nodes), and no other Ray that
    may run on the same machine."""
    import ray  # noqa: F401  # puts the psutil that Ray bundles on the path

    psutil = importlib.import_module("psutil")

    me = psutil.Process(os.getpid())
    out = []
    for proc in [me, *me.children(recursive=True)]:
        try:
            name = proc.name()
            conns = proc.net_connections(kind="tcp")
        except psutil.Error:  # a worker that exited meanwhile
            continue
        for c in conns:
            if c.status == psutil.CONN_LISTEN:
                out.append((name, proc.pid, c.laddr.ip, c.laddr.port))
    return out


def off_loopback(sockets: list[tuple[str, int, str, int]]) -> list[tuple[str, int, str, int]]:
    """The sockets that listen on something other than 127.0.0.1 (all interfaces included)."""
    return [s for s in sockets if s[2] not in LOOPBACK_LISTEN]


def env_runner_node_ids(algo: Any) -> list[str]:
    """The Ray node id of each remote env runner of an RLlib algorithm."""
    # a lambda travels by value: the env runners cannot import this test helper module
    return list(
        algo.env_runner_group.foreach_env_runner(
            lambda runner: __import__("ray").get_runtime_context().get_node_id(),
            local_env_runner=False,
        )
    )
