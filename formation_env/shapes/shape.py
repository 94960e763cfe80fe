"""The :class:`Shape`: a desired formation curve, as EFD and as an exact implicit polynomial.

A shape is the task specification of formation control. Robots descend the potential of
its implicit polynomial F (phase 1) and then track its EFD parametrisation (phase 2).
"""

from __future__ import annotations

import math
import os
import re
from functools import cached_property
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from formation_env.shapes.arclength import ArcTable, arc_length, arc_table
from formation_env.shapes.efd import DEFAULT_RESAMPLE, efd_evaluate, fit_efd
from formation_env.shapes.implicit import ImplicitPolynomial, build_implicit
from formation_env.shapes.kernels import closest_on_curve, ip_and_gradient
from formation_env.shapes.validation import (
    as_contour,
    check_finite_array,
    polygon_self_intersects,
    polygon_signed_area,
)

__all__ = ["Shape", "MAX_HARMONICS"]

#: largest number of harmonics whose IP we build (degree 2n = 24)
MAX_HARMONICS = 12
#: harmonics below this fraction of the shape size are fitting noise and are dropped
DEFAULT_HARMONIC_TOL = 1e-6
#: samples of the curve used for closest-point search and containment
_CURVE_SAMPLES = 4096
_COARSE_SAMPLES = 256


class Shape:
    """A closed formation curve: EFD coefficients (eq. 2) and the exact IP (eq. 5).

    Build one with :meth:`from_points`, :meth:`from_efd`, :meth:`from_file` or
    :func:`formation_env.shapes.get_shape`. Every method vectorises over any leading
    shape of its input. A shape is immutable (its arrays are read-only), so one cached
    library shape can be shared by every env.

    Conventions:
        * the parametrisation runs counter-clockwise, whatever the input orientation;
        * ``F < 0`` inside, ``F > 0`` outside, and F is scaled so that the arc-length
          mean of ``‖∇F‖`` over the curve is 1: F is a first-order signed distance;
        * ``size`` is half the diagonal of the curve's bounding box.

    Attributes:
        a0, c0: constant terms of eq. (2) (the curve's mean point).
        coeffs: ``(n, 4)`` rows ``[a_k, b_k, c_k, d_k]``.
        name: a label used in plots and tables.
    """

    def __init__(
        self,
        a0: float,
        c0: float,
        coeffs: np.ndarray,
        *,
        name: str = "custom",
        _checked: bool = False,
    ) -> None:
        if not _checked:
            a0, c0, coeffs = _check_efd(a0, c0, coeffs)
        self.a0 = float(a0)
        self.c0 = float(c0)
        self.coeffs = np.array(coeffs, dtype=np.float64)
        self.coeffs.setflags(write=False)
        self.name = name
        theta = np.linspace(0.0, 2.0 * np.pi, _CURVE_SAMPLES, endpoint=False)
        pts = efd_evaluate(self.a0, self.c0, self.coeffs, theta)  # (K, 2)
        area = polygon_signed_area(pts)
        if abs(area) <= 1e-9 * float(np.max(np.ptp(pts, axis=0))) ** 2:
            raise ValueError("the EFD curve has zero area")
        if area < 0:  # make the parametrisation counter-clockwise: θ -> -θ
            self.coeffs = self.coeffs * np.array([1.0, -1.0, 1.0, -1.0])
            self.coeffs.setflags(write=False)
            pts = efd_evaluate(self.a0, self.c0, self.coeffs, theta)
        if polygon_self_intersects(pts[:: max(1, _CURVE_SAMPLES // 1024)]):
            raise ValueError(
                "the EFD curve intersects itself; use more harmonics or a smoother contour"
            )
        self._theta_samples = theta
        self._curve = pts
        self._tree = cKDTree(pts)
        self._coarse = efd_evaluate(  # (256, 2): the coarse pass of `closest`
            self.a0,
            self.c0,
            self.coeffs,
            np.arange(_COARSE_SAMPLES) * (2.0 * np.pi / _COARSE_SAMPLES),
        )
        self._ip = self._build_ip()
        # private writeable copies for the kernels: numba compiles one specialisation per
        # array type, and the fused step passes writeable arrays too (one compilation)
        self._kernel_center = np.array(self._ip.center)
        self._kernel_cheb = np.array(self._ip.cheb_coeffs)
        if not _checked:
            from formation_env.shapes.diagnostics import check_bars

            check_bars(self)
        self._frozen = True

    def __setattr__(self, name: str, value: Any) -> None:
        # shapes are shared (the library caches them): rebinding an attribute of one
        # would change every env that uses it
        if getattr(self, "_frozen", False):
            raise AttributeError(f"a Shape is immutable; cannot set {name!r}")
        object.__setattr__(self, name, value)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_efd(cls, a0: float, c0: float, coeffs: np.ndarray, *, name: str = "custom") -> Shape:
        """A shape from EFD coefficients ``coeffs: (n, 4)`` = ``[a_k, b_k, c_k, d_k]``."""
        return cls(a0, c0, coeffs, name=name)

    @classmethod
    def from_points(
        cls,
        points: np.ndarray,
        n_harmonics: int = 7,
        *,
        name: str = "custom",
        harmonic_tol: float = DEFAULT_HARMONIC_TOL,
    ) -> Shape:
        """Fit a closed contour ``points: (M, 2)`` (either orientation, any spacing).

        The contour is resampled by arc length and eq. (4) gives the coefficients.
        Harmonics whose amplitude is below ``harmonic_tol × size`` are fitting noise of
        a symmetric contour (their exact value is 0); they are set to zero so that the
        IP gets its minimal degree.
        """
        pts = as_contour(points)
        if isinstance(n_harmonics, bool) or not isinstance(n_harmonics, (int, np.integer)):
            raise ValueError(f"n_harmonics must be an integer, got {n_harmonics!r}")
        if n_harmonics < 1:
            raise ValueError(f"n_harmonics must be >= 1, got {n_harmonics}")
        nyquist = len(pts) // 2 - 1
        if n_harmonics > nyquist:
            raise ValueError(
                f"n_harmonics={n_harmonics} needs at least {2 * n_harmonics + 2} contour "
                f"points, got {len(pts)} (at most {nyquist} harmonics are supported by "
                "this sampling)"
            )
        if n_harmonics > MAX_HARMONICS:
            raise ValueError(f"n_harmonics must be <= {MAX_HARMONICS}, got {n_harmonics}")
        if (
            isinstance(harmonic_tol, bool)
            or not isinstance(harmonic_tol, (int, float, np.integer, np.floating))
            or not (math.isfinite(harmonic_tol) and harmonic_tol >= 0)
        ):
            raise ValueError(f"harmonic_tol must be a finite number >= 0, got {harmonic_tol!r}")
        a0, c0, coeffs = fit_efd(pts, int(n_harmonics), DEFAULT_RESAMPLE)
        size = 0.5 * float(np.linalg.norm(np.ptp(pts, axis=0)))
        amp = np.sqrt((coeffs**2).sum(axis=1))
        coeffs[amp < harmonic_tol * size] = 0.0
        return cls(a0, c0, coeffs, name=name)

    @classmethod
    def from_file(
        cls, path: str | os.PathLike[str], n_harmonics: int = 7, *, name: str | None = None
    ) -> Shape:
        """Read a contour (x, y per row) from ``.csv``, ``.npy`` or whitespace text.

        Text files may start with a UTF-8 byte-order mark (Excel's "CSV UTF-8") and one
        header row whose fields are all non-numeric (``x,y``); ``#`` starts a comment.
        Any other row that is not two numbers is refused with its line number, never
        skipped: dropping a data row would quietly give another shape.
        """
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ValueError(f"contour file not found: {path}")
        ext = os.path.splitext(path)[1].lower()
        try:
            if ext == ".npy":
                data = np.load(path, allow_pickle=False)
            elif ext == ".csv":
                data = _read_text(path, delimiter=",")
            else:
                data = _read_text(path, delimiter=None)
        except (OSError, ValueError) as exc:
            raise ValueError(f"cannot read a contour from {path}: {exc}") from exc
        label = name or os.path.splitext(os.path.basename(path))[0]
        return cls.from_points(data, n_harmonics=n_harmonics, name=label)

    # ------------------------------------------------------------------ properties
    @property
    def n_harmonics(self) -> int:
        """Number of harmonics n in eq. (2)."""
        return int(len(self.coeffs))

    @property
    def degree(self) -> int:
        """Total degree of the IP (2n, or less where the curve allows)."""
        return self._ip.degree

    @property
    def implicit(self) -> ImplicitPolynomial:
        """The normalised IP in its Chebyshev form (what :meth:`ip` evaluates)."""
        return self._ip

    @property
    def ip_frame(self) -> tuple[np.ndarray, float]:
        """``(center, scale)``: the frame ``u = (xy - center) / scale`` of ``ip_coefficients``."""
        return self._ip.center.copy(), self._ip.scale

    @cached_property
    def ip_coefficients(self) -> np.ndarray:
        """``a_ij`` of eq. (5) with ``F = Σ a_ij u^i v^j``, ``(u, v)`` in :attr:`ip_frame`.

        The monomial form is given for users who want the paper's notation; the library
        evaluates the better-conditioned Chebyshev form of the same polynomial.
        """
        out = self._ip.monomial_coefficients()
        out.setflags(write=False)
        return out

    @cached_property
    def center(self) -> np.ndarray:
        """Centre of the curve's bounding box, (2,) (read-only: shapes are shared)."""
        out = 0.5 * (self._curve.min(axis=0) + self._curve.max(axis=0))
        out.setflags(write=False)
        return out

    @cached_property
    def size(self) -> float:
        """Characteristic length: half the bounding-box diagonal."""
        return 0.5 * float(np.linalg.norm(np.ptp(self._curve, axis=0)))

    @cached_property
    def perimeter(self) -> float:
        """Length of the EFD curve (trapezoid rule on 4096 samples, spectrally accurate)."""
        speed = np.linalg.norm(self.efd_derivative(self._theta_samples), axis=-1)
        return float(speed.mean() * 2.0 * np.pi)

    @cached_property
    def arc_table(self) -> ArcTable:
        """The arc-length table of the curve (:mod:`formation_env.shapes.arclength`)."""
        return arc_table(self.a0, self.c0, self.coeffs)

    def arc_length(self, theta: np.ndarray | float) -> np.ndarray:
        """Arc length ``s(θ)`` from θ = 0 counter-clockwise, in ``[0, perimeter)``, ``(...)``."""
        return arc_length(self.arc_table, check_finite_array("theta", theta))

    @cached_property
    def area(self) -> float:
        """Enclosed area (positive)."""
        return abs(polygon_signed_area(self._curve))

    # ------------------------------------------------------------------ EFD
    def efd(self, theta: np.ndarray | float) -> np.ndarray:
        """Points of eq. (2) at parameters ``theta: (...)``; returns ``(..., 2)``."""
        return efd_evaluate(self.a0, self.c0, self.coeffs, check_finite_array("theta", theta), 0)

    def efd_derivative(self, theta: np.ndarray | float, order: int = 1) -> np.ndarray:
        """``d^order x / dθ^order`` of eq. (2), ``(..., 2)``; ``order`` is 1 or 2 (or more)."""
        if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
            raise ValueError(f"order must be an integer >= 1, got {order!r}")
        theta = check_finite_array("theta", theta)
        return efd_evaluate(self.a0, self.c0, self.coeffs, theta, int(order))

    def sample(self, n: int) -> np.ndarray:
        """``n`` points at equally spaced parameters, ``(n, 2)``."""
        return self.efd(np.linspace(0.0, 2.0 * np.pi, n, endpoint=False))

    # ------------------------------------------------------------------ IP
    def ip_and_gradient(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """F ``(...,)`` and its analytic gradient ``(..., 2)`` in one pass (the fast kernel)."""
        return ip_and_gradient(_points(xy), self._kernel_center, self._ip.scale, self._kernel_cheb)

    def ip(self, xy: np.ndarray) -> np.ndarray:
        """F at ``xy: (..., 2)``, shaped ``(...,)``."""
        return self.ip_and_gradient(xy)[0]

    def ip_gradient(self, xy: np.ndarray) -> np.ndarray:
        """∇F at ``xy: (..., 2)``, shaped ``(..., 2)`` (analytic, not finite differences)."""
        return self.ip_and_gradient(xy)[1]

    def ip_hessian(self, xy: np.ndarray) -> np.ndarray:
        """∇²F, ``(..., 2, 2)`` (numpy; for analysis, not for hot paths)."""
        return self._ip.hessian_reference(xy)

    # ------------------------------------------------------------------ geometry
    def closest(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest curve point: ``(theta, distance)``, each ``(...,)``.

        A coarse pass over 256 curve samples finds every local minimum that could be the
        global one; safeguarded Newton on ``d/dθ ‖x(θ) − p‖² = 0`` refines each (numba),
        to round-off, far below 1e-6 of the shape's size.
        """
        xy = _points(xy)
        lead = xy.shape[:-1]
        theta, dist = closest_on_curve(self.a0, self.c0, self.coeffs, self._coarse, xy)
        return theta.reshape(lead), dist.reshape(lead)

    def signed_distance(self, xy: np.ndarray) -> np.ndarray:
        """Geometric distance to the curve, negative inside, ``(...,)``."""
        _, dist = self.closest(xy)
        return np.where(self.contains(xy), -dist, dist)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Whether points lie strictly inside the EFD curve, bool ``(...,)``.

        Decided geometrically (point in the 4096-gon of the curve), independently of F,
        so that tests can check the IP's sign against it.
        """
        xy = _points(xy)
        lead = xy.shape[:-1]
        inside = self._path.contains_points(xy.reshape(-1, 2)) if xy.size else np.zeros(0, bool)
        return np.asarray(inside, dtype=bool).reshape(lead)

    @cached_property
    def _path(self) -> Any:
        from matplotlib.path import Path

        return Path(np.vstack([self._curve, self._curve[:1]]), closed=True)

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self, arena: float = 3.0, grid: int = 241) -> dict[str, Any]:
        """Numerical health of the IP; see :func:`formation_env.shapes.diagnostics.diagnose`."""
        from formation_env.shapes.diagnostics import diagnose

        return diagnose(self, arena=arena, grid=grid)

    # ------------------------------------------------------------------ internals
    def _build_ip(self) -> ImplicitPolynomial:
        # trailing zero harmonics carry no information; the degree follows the top one
        amp = np.sqrt((self.coeffs**2).sum(axis=1))
        top = int(np.nonzero(amp > 1e-14 * amp.max())[0].max()) + 1
        raw = build_implicit(self.a0, self.c0, self.coeffs[:top], self._curve)
        # normalise: arc-length mean of ‖∇F‖ over the curve = 1, and F < 0 inside
        f, g = ip_and_gradient(
            self._curve, np.array(raw.center), raw.scale, np.array(raw.cheb_coeffs)
        )
        speed = np.linalg.norm(self.efd_derivative(self._theta_samples), axis=-1)
        mean_grad = float(np.sum(np.linalg.norm(g, axis=-1) * speed) / np.sum(speed))
        ip = raw.scaled(1.0 / mean_grad)
        # F must grow outwards: the sign of the mean outward derivative decides. (An
        # interior probe point can fail: symmetric shapes may have an isolated real zero
        # of F at their centre.)
        tangent = self.efd_derivative(self._theta_samples)
        outward = np.stack([tangent[:, 1], -tangent[:, 0]], axis=-1)  # ccw curve
        if float(np.sum(g * outward)) < 0:
            ip = ip.scaled(-1.0)
        return ip

    def __repr__(self) -> str:
        return (
            f"Shape(name={self.name!r}, n_harmonics={self.n_harmonics}, degree={self.degree}, "
            f"size={self.size:.3g})"
        )

    def __reduce__(self) -> tuple[Any, ...]:
        return (_rebuild, (self.a0, self.c0, np.array(self.coeffs), self.name))


def _points(xy: object) -> np.ndarray:
    """Query points as float64 ``(..., 2)``; NaN, inf or another last axis raise."""
    arr = check_finite_array("xy", xy)
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise ValueError(f"xy must have shape (..., 2), got {arr.shape}")
    return arr


def _rebuild(a0: float, c0: float, coeffs: np.ndarray, name: str) -> Shape:
    return Shape(a0, c0, coeffs, name=name, _checked=True)


#: a header field: a column name (letters first, no decimal point), optionally quoted
_LABEL = re.compile(r"""^["']?[A-Za-z_][A-Za-z0-9_ ()\[\]/-]*["']?$""")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _read_text(path: str, delimiter: str | None) -> np.ndarray:
    """The ``(M, 2)`` rows of a text contour, read line by line.

    Why not ``np.loadtxt`` with a retry: a failed parse says nothing about *which* row is
    not data, and retrying without the first row turned a byte-order mark or a typo there
    into a silently dropped point. Here a header is recognised by what it is (the first
    row, every field non-numeric) and everything else must be exactly two finite numbers.
    """
    with open(path, encoding="utf-8-sig") as f:  # utf-8-sig: strips a byte-order mark
        lines = f.read().splitlines()
    sep = "a comma" if delimiter == "," else "whitespace"
    rows: list[tuple[float, float]] = []
    seen_content = False
    for lineno, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = [t.strip() for t in (text.split(delimiter) if delimiter else text.split())]
        if not seen_content:
            seen_content = True
            if all(_LABEL.match(t) and not _is_number(t) for t in fields):
                continue  # a header row such as "x,y"
        if len(fields) != 2 or not all(_is_number(t) for t in fields):
            raise ValueError(
                f"line {lineno} is not two numbers (x, y) separated by {sep}: {line.strip()!r}"
            )
        x, y = float(fields[0]), float(fields[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"line {lineno} has a NaN or infinite coordinate: {line.strip()!r}")
        rows.append((x, y))
    if not rows:
        raise ValueError("no (x, y) rows")
    return np.array(rows, dtype=np.float64)


def _scalar(name: str, value: object) -> float:
    """One finite real number (a one-element array is not a scalar: say so, not TypeError)."""
    arr = check_finite_array(name, value)
    if arr.ndim != 0:
        raise ValueError(f"{name} must be a single number, got an array of shape {arr.shape}")
    return float(arr)


def _check_efd(a0: float, c0: float, coeffs: np.ndarray) -> tuple[float, float, np.ndarray]:
    a0 = _scalar("a0", a0)
    c0 = _scalar("c0", c0)
    co = check_finite_array("coeffs", coeffs)
    if co.ndim != 2 or co.shape[1] != 4:
        raise ValueError(f"coeffs must have shape (n, 4) = [a_k, b_k, c_k, d_k], got {co.shape}")
    if len(co) < 1:
        raise ValueError("coeffs needs at least one harmonic (n_harmonics >= 1)")
    amp = np.sqrt((co**2).sum(axis=1))
    if amp.max() == 0.0:
        raise ValueError("all harmonics are zero: the curve is a point")
    if len(co) > MAX_HARMONICS:
        raise ValueError(f"at most {MAX_HARMONICS} harmonics are supported, got {len(co)}")
    nonzero = np.nonzero(amp > 1e-14 * amp.max())[0] + 1
    g = int(np.gcd.reduce(nonzero))
    if g > 1:
        raise ValueError(
            f"only harmonics that are multiples of {g} are non-zero: this parametrisation "
            f"traverses the curve {g} times; divide the harmonic indices by {g}"
        )
    return a0, c0, co
