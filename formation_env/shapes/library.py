"""The shape library: named shapes with size parameters, random shapes, and loading.

Shapes are centred on the origin with a size of about 1, the scale of the paper's
simulations (whose single robot starts at (2.5, -2)).
"""

from __future__ import annotations

import hashlib
import inspect
import os
from collections import OrderedDict
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import numpy as np

from formation_env.shapes.efd import resample_by_arc_length
from formation_env.shapes.shape import MAX_HARMONICS, Shape

__all__ = [
    "check_random_shape_params",
    "get_shape",
    "list_shapes",
    "load_shape",
    "random_shape",
    "shape_builders",
]

_CONTOUR_POINTS = 1024


def _polygon(vertices: np.ndarray, n: int = _CONTOUR_POINTS) -> np.ndarray:
    return resample_by_arc_length(np.asarray(vertices, dtype=np.float64), n)


def _radial(r: Callable[[np.ndarray], np.ndarray], n: int = _CONTOUR_POINTS) -> np.ndarray:
    phi = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    rr = r(phi)
    return np.stack([rr * np.cos(phi), rr * np.sin(phi)], axis=-1)


def _positive(name: str, value: float) -> float:
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


def circle(radius: float = 1.0) -> Shape:
    """A circle: 1 harmonic, IP degree 2."""
    r = _positive("radius", radius)
    return Shape.from_efd(0.0, 0.0, np.array([[r, 0.0, 0.0, r]]), name="circle")


def ellipse(a: float = 1.0, b: float = 0.6, angle: float = 0.0) -> Shape:
    """The ellipse of the paper's Fig. 6 and 9: 1 harmonic, IP degree 2.

    Args:
        a, b: semi-axes. angle: rotation of the ``a`` axis, in radians.
    """
    a, b = _positive("a", a), _positive("b", b)
    ca, sa = np.cos(angle), np.sin(angle)
    coeffs = np.array([[a * ca, -b * sa, a * sa, b * ca]])
    return Shape.from_efd(0.0, 0.0, coeffs, name="ellipse")


def quadrangle(scale: float = 1.0, n_harmonics: int = 3) -> Shape:
    """An irregular quadrangle as in the paper's Fig. 1: 3 harmonics, IP degree 6."""
    s = _positive("scale", scale)
    v = s * np.array([[-1.0, -0.75], [1.05, -0.55], [0.8, 0.85], [-0.75, 0.7]])
    return Shape.from_points(_polygon(v), n_harmonics, name="quadrangle")


def star(
    n_harmonics: int = 7, points: int | None = None, radius: float = 1.0, depth: float = 0.2
) -> Shape:
    """A smooth star ``r = R (1 + depth cos(p φ))``.

    With the default ``points = n_harmonics - 1`` the top harmonic is ``p + 1 = n``, so the
    IP has degree 2n: 7 harmonics / degree 14 (a 6-point star, Figs. 7 and 10) or
    6 harmonics / degree 12 (a 5-point star, Fig. 2).
    """
    p = n_harmonics - 1 if points is None else int(points)
    if p < 2:
        raise ValueError(f"a star needs points >= 2, got {p}")
    if not 0 < depth < 1:
        raise ValueError(f"depth must be in (0, 1), got {depth}")
    r = _positive("radius", radius)
    pts = _radial(lambda phi: r * (1.0 + depth * np.cos(p * phi)))
    return Shape.from_points(pts, n_harmonics, name="star")


def spiky_star(
    points: int = 5, outer: float = 1.0, inner: float = 0.45, n_harmonics: int = 7
) -> Shape:
    """A star polygon with sharp spikes (its potential has traps)."""
    if points < 3:
        raise ValueError(f"a star polygon needs points >= 3, got {points}")
    outer, inner = _positive("outer", outer), _positive("inner", inner)
    if inner >= outer:
        raise ValueError("inner must be smaller than outer")
    ang = np.arange(2 * points) * np.pi / points + np.pi / 2
    rad = np.where(np.arange(2 * points) % 2 == 0, outer, inner)
    v = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=-1)
    return Shape.from_points(_polygon(v), n_harmonics, name="spiky_star")


def rounded_rectangle(
    width: float = 2.0, height: float = 1.2, radius: float = 0.5, n_harmonics: int = 7
) -> Shape:
    """A rectangle with rounded corners."""
    w, h = _positive("width", width), _positive("height", height)
    rc = float(radius)
    if not 0 <= rc <= min(w, h) / 2:
        raise ValueError(f"radius must be in [0, min(width, height)/2], got {radius}")
    corners = [
        (w / 2 - rc, h / 2 - rc),
        (-w / 2 + rc, h / 2 - rc),
        (-w / 2 + rc, -h / 2 + rc),
        (w / 2 - rc, -h / 2 + rc),
    ]
    pts = []
    for q, (cx, cy) in enumerate(corners):
        a = np.linspace(q * np.pi / 2, (q + 1) * np.pi / 2, 64)
        pts.append(np.stack([cx + rc * np.cos(a), cy + rc * np.sin(a)], axis=-1))
    v = np.concatenate(pts)
    return Shape.from_points(_polygon(v), n_harmonics, name="rounded_rectangle")


def heart(scale: float = 1.0, n_harmonics: int = 7) -> Shape:
    """The classic heart curve (non-convex, with a cusp that the EFD smooths)."""
    s = _positive("scale", scale)
    t = np.linspace(0.0, 2.0 * np.pi, _CONTOUR_POINTS, endpoint=False)
    x = 16 * np.sin(t) ** 3
    y = 13 * np.cos(t) - 5 * np.cos(2 * t) - 2 * np.cos(3 * t) - np.cos(4 * t)
    pts = s * np.stack([x, y + 2.5], axis=-1) / 16.0
    return Shape.from_points(pts, n_harmonics, name="heart")


def lshape(scale: float = 1.0, n_harmonics: int = 7) -> Shape:
    """An L-shaped region (non-convex)."""
    s = _positive("scale", scale)
    v = s * (np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float) - 0.8)
    return Shape.from_points(_polygon(v), n_harmonics, name="lshape")


def blob(scale: float = 1.0, n_harmonics: int = 7) -> Shape:
    """A wavy lake-like outline (non-convex), as traced from an aerial image."""
    s = _positive("scale", scale)
    pts = _radial(
        lambda phi: (
            s
            * (
                1.0
                + 0.18 * np.cos(2 * phi + 0.4)
                + 0.12 * np.sin(3 * phi)
                + 0.06 * np.cos(5 * phi + 1.0)
            )
        )
    )
    return Shape.from_points(pts, n_harmonics, name="blob")


_BUILDERS: dict[str, Callable[..., Shape]] = {
    "circle": circle,
    "ellipse": ellipse,
    "quadrangle": quadrangle,
    "star": star,
    "spiky_star": spiky_star,
    "rounded_rectangle": rounded_rectangle,
    "heart": heart,
    "lshape": lshape,
    "blob": blob,
}


def shape_builders() -> dict[str, Callable[..., Shape]]:
    """The builder function of each library shape (their docstrings say what they draw)."""
    return dict(_BUILDERS)


def list_shapes() -> list[str]:
    """Names accepted by :func:`get_shape`."""
    return sorted(_BUILDERS)


@lru_cache(maxsize=64)
def _cached(name: str, params: tuple[tuple[str, Any], ...]) -> Shape:
    return _BUILDERS[name](**dict(params))


def get_shape(name: str, **params: Any) -> Shape:
    """A library shape by name, with its size parameters (cached: shapes are immutable).

    Raises:
        ValueError: an unknown name (the message lists the known ones) or parameter.
    """
    if name not in _BUILDERS:
        raise ValueError(f"unknown shape {name!r}; known shapes: {', '.join(list_shapes())}")
    sig = inspect.signature(_BUILDERS[name])
    unknown = sorted(set(params) - set(sig.parameters))
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {unknown} for shape {name!r}; valid: {', '.join(sig.parameters)}"
        )
    try:
        return _cached(name, tuple(sorted(params.items())))
    except TypeError as exc:  # unhashable parameter values
        raise ValueError(f"shape parameters must be plain numbers: {exc}") from exc


def load_shape(name_or_path: str | os.PathLike[str] | Shape, **params: Any) -> Shape:
    """A :class:`Shape` from a library name, a contour file's path, or a Shape itself.

    This is what every ``--shape`` option of the CLI accepts. Files are cached by their
    content (an unchanged file gives the same Shape object, so its grids are reused).
    """
    if isinstance(name_or_path, Shape):
        return name_or_path
    text = os.fspath(name_or_path)
    if text in _BUILDERS:
        return get_shape(text, **params)
    if os.path.isfile(text):
        return _load_file(text, params)
    raise ValueError(
        f"{text!r} is neither a library shape ({', '.join(list_shapes())}) nor a contour file"
    )


#: contour files fitted so far, by content: (sha256, file name, params) -> Shape
_FILE_SHAPES: OrderedDict[tuple[str, str, tuple[tuple[str, Any], ...]], Shape] = OrderedDict()
_FILE_CACHE_SIZE = 32


def _load_file(path: str, params: dict[str, Any]) -> Shape:
    """``Shape.from_file``, cached by the file's content hash.

    Why: an env built from a contour file would otherwise refit the EFD and the IP and
    rebuild the closest-point grid (cached per Shape object) at every construction,
    ~0.7 s each; an edited file has another hash and is fitted anew.
    """
    with open(path, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    try:
        key = (digest, os.path.basename(path), tuple(sorted(params.items())))
        hash(key)
    except TypeError as exc:
        raise ValueError(f"shape parameters must be plain numbers: {exc}") from exc
    shape = _FILE_SHAPES.get(key)
    if shape is None:
        shape = Shape.from_file(path, **params)
        _FILE_SHAPES[key] = shape
        while len(_FILE_SHAPES) > _FILE_CACHE_SIZE:
            _FILE_SHAPES.popitem(last=False)
    else:
        _FILE_SHAPES.move_to_end(key)
    return shape


def check_random_shape_params(n_harmonics: Any, roughness: Any) -> tuple[int, float]:
    """``(n_harmonics, roughness)`` of :func:`random_shape`, checked, as ``(int, float)``.

    Why a separate check: a value out of range made every draw fail inside the retry
    loop, which then blamed the roughness after 50 draws; a :class:`ShapePool` only draws
    on first use, so it accepted such values until an episode needed a shape.

    Raises:
        ValueError: ``n_harmonics`` not an integer in ``1 .. MAX_HARMONICS`` (1 gives the
            unit circle), or ``roughness`` not a number in the open interval (0, 1).
    """
    if (
        isinstance(n_harmonics, bool)
        or not isinstance(n_harmonics, (int, np.integer))
        or not 1 <= n_harmonics <= MAX_HARMONICS
    ):
        raise ValueError(
            f"n_harmonics must be an integer in 1..{MAX_HARMONICS}, got {n_harmonics!r}"
        )
    if (
        isinstance(roughness, bool)
        or not isinstance(roughness, (int, float, np.integer, np.floating))
        or not 0.0 < float(roughness) < 1.0
    ):
        raise ValueError(f"roughness must be a number in (0, 1), got {roughness!r}")
    return int(n_harmonics), float(roughness)


def random_shape(
    rng: np.random.Generator, n_harmonics: int = 7, roughness: float = 0.25, max_tries: int = 50
) -> Shape:
    """A random star-shaped closed curve, fitted with ``n_harmonics`` harmonics.

    The radius ``r(φ) = 1 + Σ_{k=2..n} (α_k cos kφ + β_k sin kφ)`` has coefficients drawn
    from ``rng`` with standard deviation ``roughness / k``; draws whose radius dips below
    0.35 or whose fitted curve self-intersects are redrawn (from the same generator, so the
    result is a deterministic function of the generator's state).
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator (e.g. env.np_random)")
    n_harmonics, roughness = check_random_shape_params(n_harmonics, roughness)
    k = np.arange(2, n_harmonics + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, _CONTOUR_POINTS, endpoint=False)
    for _ in range(max_tries):
        alpha = rng.normal(0.0, roughness / k)
        beta = rng.normal(0.0, roughness / k)
        r = 1.0 + np.cos(np.outer(phi, k)) @ alpha + np.sin(np.outer(phi, k)) @ beta
        if r.min() < 0.35:
            continue
        pts = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
        try:
            return Shape.from_points(pts, n_harmonics, name="random")
        except ValueError:
            continue
    raise ValueError(f"no valid random shape in {max_tries} draws; lower the roughness")
