"""Elliptic Fourier descriptors, eq. (2)-(4) of the paper.

Eq. (4) is a discrete Fourier sum over samples whose parameter is ``t_i = 2π s_i / L``
(``s_i`` the arc length up to sample i, see the errata). We therefore resample the contour
uniformly by arc length first, after which eq. (4) reads ``t_i = 2π i / M``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "DEFAULT_RESAMPLE",
    "resample_by_arc_length",
    "fit_efd",
    "efd_evaluate",
]

#: number of arc-length samples used for eq. (4); far above any Nyquist limit we allow
DEFAULT_RESAMPLE = 4096


def resample_by_arc_length(points: np.ndarray, n_samples: int) -> np.ndarray:
    """Resample the closed polygon ``points: (M, 2)`` at ``n_samples`` equal arc-length steps."""
    closed = np.vstack([points, points[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    su = np.linspace(0.0, s[-1], n_samples, endpoint=False)
    return np.stack([np.interp(su, s, closed[:, 0]), np.interp(su, s, closed[:, 1])], axis=-1)


def fit_efd(
    points: np.ndarray, n_harmonics: int, n_samples: int = DEFAULT_RESAMPLE
) -> tuple[float, float, np.ndarray]:
    """Eq. (4) on an arc-length resampling of ``points``.

    Returns:
        ``(a0, c0, coeffs)`` with ``coeffs: (n_harmonics, 4)`` rows ``[a_k, b_k, c_k, d_k]``
        in the naming of eq. (2) (``a, b`` for x, ``c, d`` for y).
    """
    samples = resample_by_arc_length(points, n_samples)  # (M, 2)
    t = 2.0 * np.pi * np.arange(n_samples) / n_samples
    k = np.arange(1, n_harmonics + 1)[:, None]
    cos_kt, sin_kt = np.cos(k * t), np.sin(k * t)  # (n, M)
    scale = 2.0 / n_samples
    x, y = samples[:, 0], samples[:, 1]
    coeffs = np.stack(
        [scale * cos_kt @ x, scale * sin_kt @ x, scale * cos_kt @ y, scale * sin_kt @ y], axis=-1
    )
    return float(x.mean()), float(y.mean()), coeffs


def efd_evaluate(
    a0: float, c0: float, coeffs: np.ndarray, theta: np.ndarray, order: int = 0
) -> np.ndarray:
    """Eq. (2) or its ``order``-th derivative with respect to theta; returns ``(..., 2)``."""
    theta = np.asarray(theta, dtype=np.float64)
    k = np.arange(1, len(coeffs) + 1, dtype=np.float64)
    kt = theta[..., None] * k  # (..., n)
    c, s = np.cos(kt), np.sin(kt)
    # d^m/dθ^m of (cos kθ, sin kθ) cycles with period 4
    m = order % 4
    kp = k**order
    if m == 0:
        fc, fs = c, s
    elif m == 1:
        fc, fs = -s, c
    elif m == 2:
        fc, fs = -c, -s
    else:
        fc, fs = s, -c
    fc, fs = fc * kp, fs * kp
    x = fc @ coeffs[:, 0] + fs @ coeffs[:, 1]
    y = fc @ coeffs[:, 2] + fs @ coeffs[:, 3]
    if order == 0:
        x, y = x + a0, y + c0
    return np.stack([x, y], axis=-1)
