"""Learned-policy inference whose result for a robot does not depend on the batch it is in.

Why: a float32 ``Linear`` layer on the CPU is a BLAS GEMM, and the GEMM library picks its
kernel by the matrix shape as well as by the CPU. Measured with torch 2.13 (MKL) on an
AMD EPYC with AVX-512, a three-layer MLP gives other last bits for a row when the batch
has fewer than 8 rows than when it has 8 or more. So the same policy, on the same
observation, acted differently in the per-env harness (one swarm, ``N`` rows) and in the
batched one (``B·N`` rows), and the closed loop amplified that last bit into different
episode records.

:func:`forward_in_fixed_chunks` runs every forward pass on blocks of exactly
:data:`INFERENCE_ROWS` rows (the last block padded with copies of the first row), so every
GEMM has one shape whatever the batch, and a row's result depends only on its own input.
That is what makes the promise in ``docs/architecture.md`` ("Determinism") hold for
learned policies: on one machine and software stack, the same seed gives the same episode
at any batch size and thread count. Across CPUs the kernels themselves differ; that part of
the promise is a tolerance, not bits.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["INFERENCE_ROWS", "forward_in_fixed_chunks"]

#: the one batch height every learned-policy forward pass runs at: large enough for the
#: GEMM libraries' blocked kernels (the small-batch paths end well below it), small enough
#: that padding one swarm of a few robots costs little (about 40 µs for the shipped MLPs)
INFERENCE_ROWS = 256


def forward_in_fixed_chunks(
    forward: Callable[[NDArray[np.float32]], NDArray[np.float32]],
    rows: NDArray[np.float32],
) -> NDArray[np.float32]:
    """``forward`` applied to ``rows`` ``(M, D)`` in blocks of :data:`INFERENCE_ROWS` rows.

    Args:
        forward: maps a ``(INFERENCE_ROWS, D)`` float32 block to ``(INFERENCE_ROWS, K)``; row
            ``i`` of its output must depend on row ``i`` of its input only (a per-robot
            actor, as every policy of this package is).
        rows: the observations, one per robot, ``(M, D)``.

    Returns:
        ``(M, K)``, row ``i`` the output for ``rows[i]``.
    """
    rows = np.ascontiguousarray(rows, dtype=np.float32)
    if rows.ndim != 2:
        raise ValueError(f"rows must be (M, D), got shape {rows.shape}")
    m = rows.shape[0]
    if m == 0:
        zeros = np.zeros((INFERENCE_ROWS, rows.shape[1]), dtype=np.float32)
        return np.asarray(forward(zeros))[:0]
    blocks = -(-m // INFERENCE_ROWS)
    padded = np.empty((blocks * INFERENCE_ROWS, rows.shape[1]), dtype=np.float32)
    padded[:m] = rows
    padded[m:] = rows[0]  # a real observation: padding never feeds the net unusual inputs
    outs = [
        np.asarray(forward(padded[i : i + INFERENCE_ROWS]))
        for i in range(0, padded.shape[0], INFERENCE_ROWS)
    ]
    return np.concatenate(outs, axis=0)[:m]
