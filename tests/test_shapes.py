"""The shape core: EFD (eq. 2-4) and the exact implicit polynomial (eq. 5)."""

from __future__ import annotations

import pickle
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env.shapes import Shape, get_shape, list_shapes, load_shape, random_shape
from formation_env.shapes.kernels import ip_and_gradient_numpy

LIBRARY = list_shapes()
EXPECTED_DEGREE = {
    "circle": 2,
    "ellipse": 2,
    "quadrangle": 6,
    "star": 14,
    "spiky_star": 12,  # 5-fold symmetry: only harmonics 1, 4, 6 survive
    "heart": 14,
    "lshape": 14,
    "blob": 14,
    "rounded_rectangle": 14,
}


def _random_shapes(count: int, seed: int = 123) -> list[Shape]:
    rng = np.random.default_rng(seed)
    return [random_shape(rng, n_harmonics=7) for _ in range(count)]


def _check_residual_and_sign(shape: Shape, grid: int = 121) -> None:
    theta = np.linspace(0.0, 2.0 * np.pi, 5000, endpoint=False)
    f, g = shape.ip_and_gradient(shape.efd(theta))
    gn = np.linalg.norm(g, axis=-1)
    assert np.max(np.abs(f) / gn) <= 1e-6 * shape.size
    half = 3.0 * shape.size
    xs = np.linspace(-half, half, grid) + shape.center[0]
    ys = np.linspace(-half, half, grid) + shape.center[1]
    pts = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)
    _, dist = shape.closest(pts)
    far = dist > 0.02 * shape.size
    sign_inside = shape.ip(pts) < 0
    assert np.array_equal(sign_inside[far], shape.contains(pts)[far])


@pytest.mark.parametrize("name", LIBRARY)
def test_library_shape_is_exact_and_signed(name: str) -> None:
    shape = get_shape(name)
    assert shape.degree == EXPECTED_DEGREE[name]
    _check_residual_and_sign(shape)


def test_paper_star_forms() -> None:
    fig2 = get_shape("star", n_harmonics=6)
    fig7 = get_shape("star")
    assert (fig2.n_harmonics, fig2.degree) == (6, 12)
    assert (fig7.n_harmonics, fig7.degree) == (7, 14)
    assert get_shape("quadrangle").n_harmonics == 3


@pytest.mark.parametrize("shape", _random_shapes(6), ids=lambda s: "random")
def test_random_seven_harmonic_shapes(shape: Shape) -> None:
    assert shape.degree == 14
    _check_residual_and_sign(shape, grid=81)


@settings(max_examples=8, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1))
def test_random_shapes_property(seed: int) -> None:
    shape = random_shape(np.random.default_rng(seed), n_harmonics=int(seed % 7) + 1)
    theta = np.linspace(0.0, 2.0 * np.pi, 2000, endpoint=False)
    f, g = shape.ip_and_gradient(shape.efd(theta))
    assert np.max(np.abs(f) / np.linalg.norm(g, axis=-1)) <= 1e-6 * shape.size


@pytest.mark.parametrize("name", LIBRARY)
def test_gradient_normalisation(name: str) -> None:
    """The arc-length mean of ‖∇F‖ over the curve is 1."""
    shape = get_shape(name)
    theta = np.linspace(0.0, 2.0 * np.pi, 4096, endpoint=False)
    _, g = shape.ip_and_gradient(shape.efd(theta))
    speed = np.linalg.norm(shape.efd_derivative(theta), axis=-1)
    mean = np.sum(np.linalg.norm(g, axis=-1) * speed) / np.sum(speed)
    assert mean == pytest.approx(1.0, rel=1e-9)


def test_circle_matches_closed_form() -> None:
    """For a circle of radius r the normalised IP is (x² + y² − r²) / (2r)."""
    r = 1.3
    shape = get_shape("circle", radius=r)
    pts = np.random.default_rng(0).uniform(-4, 4, size=(500, 2))
    f, g = shape.ip_and_gradient(pts)
    np.testing.assert_allclose(f, (np.sum(pts**2, -1) - r**2) / (2 * r), atol=1e-12)
    np.testing.assert_allclose(g, pts / r, atol=1e-12)
    theta, dist = shape.closest(pts)
    np.testing.assert_allclose(dist, np.abs(np.linalg.norm(pts, axis=-1) - r), atol=1e-10)
    np.testing.assert_allclose(
        np.angle(np.exp(1j * (theta - np.arctan2(pts[:, 1], pts[:, 0])))), 0, atol=1e-8
    )
    np.testing.assert_array_equal(shape.contains(pts), np.linalg.norm(pts, axis=-1) < r)


def test_ellipse_matches_closed_form() -> None:
    a, b = 1.0, 0.6
    shape = get_shape("ellipse", a=a, b=b)
    pts = np.random.default_rng(1).uniform(-3, 3, size=(300, 2))
    f = shape.ip(pts)
    q = pts[:, 0] ** 2 / a**2 + pts[:, 1] ** 2 / b**2 - 1.0
    ratio = f / q
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-10)  # same polynomial up to scale
    assert ratio[0] > 0


@pytest.mark.parametrize("name", ["star", "heart", "quadrangle"])
def test_gradient_against_finite_differences(name: str) -> None:
    shape = get_shape(name)
    pts = np.random.default_rng(2).uniform(-2, 2, size=(200, 2))
    h = 1e-6
    fd = np.stack(
        [
            (shape.ip(pts + [h, 0]) - shape.ip(pts - [h, 0])) / (2 * h),
            (shape.ip(pts + [0, h]) - shape.ip(pts - [0, h])) / (2 * h),
        ],
        axis=-1,
    )
    g = shape.ip_gradient(pts)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-5 * np.abs(g).max())


@pytest.mark.parametrize("n", [1, 7, 5000, 20000])
def test_fast_kernel_equals_reference(n: int) -> None:
    shape = get_shape("star")
    pts = np.random.default_rng(3).uniform(-3, 3, size=(n, 2))
    ip = shape.implicit
    f_ref, g_ref = ip_and_gradient_numpy(pts, ip.center, ip.scale, ip.cheb_coeffs)
    f, g = shape.ip_and_gradient(pts)
    scale = 1.0 + np.abs(f_ref)
    assert np.max(np.abs(f - f_ref) / scale) <= 1e-9
    assert np.max(np.abs(g - g_ref) / (1.0 + np.abs(g_ref))) <= 1e-9


def test_monomial_coefficients_reproduce_f() -> None:
    from numpy.polynomial import polynomial as P

    shape = get_shape("star")
    center, scale = shape.ip_frame
    a = shape.ip_coefficients
    assert a.shape == (15, 15)
    pts = np.random.default_rng(4).uniform(-1.5, 1.5, size=(200, 2))
    u = (pts - center) / scale
    np.testing.assert_allclose(P.polyval2d(u[:, 0], u[:, 1], a), shape.ip(pts), atol=1e-9)


def test_vectorises_over_leading_shapes() -> None:
    shape = get_shape("heart")
    pts = np.random.default_rng(5).uniform(-2, 2, size=(3, 4, 5, 2))
    f, g = shape.ip_and_gradient(pts)
    assert f.shape == (3, 4, 5) and g.shape == (3, 4, 5, 2)
    assert shape.ip(pts).shape == (3, 4, 5)
    theta, dist = shape.closest(pts)
    assert theta.shape == dist.shape == (3, 4, 5)
    assert shape.contains(pts).shape == (3, 4, 5)
    assert shape.efd(np.zeros((2, 3))).shape == (2, 3, 2)
    np.testing.assert_allclose(f[1, 2], shape.ip(pts[1, 2]))


def test_efd_derivatives_against_finite_differences() -> None:
    shape = get_shape("blob")
    theta = np.linspace(0, 2 * np.pi, 50)
    h = 1e-5
    d1 = (shape.efd(theta + h) - shape.efd(theta - h)) / (2 * h)
    d2 = (shape.efd(theta + h) - 2 * shape.efd(theta) + shape.efd(theta - h)) / h**2
    np.testing.assert_allclose(shape.efd_derivative(theta, 1), d1, atol=1e-8)
    np.testing.assert_allclose(shape.efd_derivative(theta, 2), d2, atol=1e-4)


@pytest.mark.parametrize("name", ["star", "lshape", "heart", "spiky_star"])
def test_closest_is_accurate(name: str) -> None:
    """Against a brute-force search over a million curve samples, refined locally."""
    shape = get_shape(name)
    rng = np.random.default_rng(6)
    pts = shape.center + rng.uniform(-2, 2, size=(40, 2)) * shape.size
    dense = np.linspace(0, 2 * np.pi, 1_000_000, endpoint=False)
    curve = shape.efd(dense)
    best = []
    for p in pts:
        d = np.linalg.norm(curve - p, axis=-1)
        i = int(np.argmin(d))
        fine = np.linspace(dense[i] - 1e-5, dense[i] + 1e-5, 2001)
        best.append(np.min(np.linalg.norm(shape.efd(fine) - p, axis=-1)))
    _, dist = shape.closest(pts)
    np.testing.assert_allclose(dist, best, atol=1e-6 * shape.size)


def test_closest_recovers_curve_parameter() -> None:
    shape = get_shape("star")
    theta = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    got, dist = shape.closest(shape.efd(theta))
    assert np.max(dist) < 1e-9
    assert np.max(np.abs(np.angle(np.exp(1j * (got - theta))))) < 1e-7


def _star_contour(m: int = 400) -> np.ndarray:
    phi = np.linspace(0, 2 * np.pi, m, endpoint=False)
    r = 1 + 0.2 * np.cos(6 * phi) + 0.05 * np.sin(2 * phi)
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)


def test_orientation_does_not_matter() -> None:
    ccw = _star_contour()
    cw = np.roll(ccw[::-1], 1, axis=0)  # same start point, opposite direction
    a = Shape.from_points(ccw, 7)
    b = Shape.from_points(cw, 7)
    pts = np.random.default_rng(7).uniform(-2, 2, size=(500, 2))
    np.testing.assert_array_equal(a.ip(pts) < 0, b.ip(pts) < 0)
    np.testing.assert_allclose(a.ip(pts), b.ip(pts), rtol=1e-6, atol=1e-9)
    # the same curve: every point of one lies on the other
    _, d = b.closest(a.sample(500))
    assert d.max() < 1e-6
    # both parametrisations run counter-clockwise
    for s in (a, b):
        t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
        p = s.efd(t)
        area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
        assert area > 0


def test_uneven_sampling_gives_the_same_curve() -> None:
    even = _star_contour(600)
    rng = np.random.default_rng(8)
    keep = np.sort(rng.choice(3000, size=900, replace=False))
    phi = np.linspace(0, 2 * np.pi, 3000, endpoint=False)[keep]
    r = 1 + 0.2 * np.cos(6 * phi) + 0.05 * np.sin(2 * phi)
    uneven = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
    a, b = Shape.from_points(even, 7), Shape.from_points(uneven, 7)
    _, d = a.closest(b.sample(400))
    assert d.max() < 5e-3 * a.size


def test_reconstruction_matches_pyefd() -> None:
    pyefd = pytest.importorskip("pyefd")
    contour = _star_contour(800)
    shape = Shape.from_points(contour, 7)
    coeffs = pyefd.elliptic_fourier_descriptors(np.vstack([contour, contour[:1]]), order=7)
    locus = pyefd.calculate_dc_coefficients(contour)
    theirs = pyefd.reconstruct_contour(coeffs, locus=locus, num_points=2000)
    _, d_ours_to_theirs = shape.closest(theirs)
    assert d_ours_to_theirs.max() < 2e-3 * shape.size
    ours = shape.sample(2000)
    from scipy.spatial import cKDTree

    d_back, _ = cKDTree(theirs).query(ours)
    assert d_back.max() < 5e-3 * shape.size


def test_fit_time_under_one_second() -> None:
    contour = _star_contour(1000)
    Shape.from_points(contour, 7)  # warm the kernels
    t0 = time.perf_counter()
    shape = Shape.from_points(contour, 7)
    assert shape.degree == 14
    assert time.perf_counter() - t0 < 1.0


def test_diagnostics_report() -> None:
    d = get_shape("heart").diagnostics(grid=121)
    for key in (
        "residual_max",
        "grad_min_over_mean",
        "critical_points",
        "n_traps",
        "extra_zero_set",
        "sign_errors",
    ):
        assert key in d
    assert d["residual_max"] < 1e-6
    assert 0 < d["grad_min_over_mean"] < 1e-2  # a heart's exact IP is nearly singular
    assert d["sign_errors"] == 0
    assert d["n_traps"] >= 1  # the plain potential has traps for a heart
    circle = get_shape("circle").diagnostics(grid=81)
    assert circle["n_traps"] == 0 and not circle["extra_zero_set"]


def test_pickle_round_trip() -> None:
    shape = get_shape("star")
    clone = pickle.loads(pickle.dumps(shape))
    pts = np.random.default_rng(9).uniform(-2, 2, size=(50, 2))
    np.testing.assert_array_equal(clone.ip(pts), shape.ip(pts))


@pytest.mark.parametrize("ext", [".csv", ".npy", ".txt"])
def test_from_file_formats(tmp_path, ext: str) -> None:
    contour = _star_contour(300)
    path = tmp_path / f"lake{ext}"
    if ext == ".npy":
        np.save(path, contour)
    elif ext == ".csv":
        np.savetxt(path, contour, delimiter=",", header="x,y", comments="")
    else:
        np.savetxt(path, contour)
    shape = Shape.from_file(path, n_harmonics=7)
    direct = Shape.from_points(contour, 7)
    np.testing.assert_allclose(shape.coeffs, direct.coeffs, atol=1e-9)
    assert load_shape(str(path)).name == "lake"
    assert load_shape("star") is get_shape("star")


# ---------------------------------------------------------------- bad input
def _square(m: int = 40) -> np.ndarray:
    t = np.linspace(0, 4, m, endpoint=False)
    return np.stack(
        [
            np.clip(np.abs((t + 0.5) % 4 - 2) - 0.5, 0, 1),
            np.clip(np.abs((t + 1.5) % 4 - 2) - 0.5, 0, 1),
        ],
        axis=-1,
    )


@pytest.mark.parametrize(
    ("points", "match"),
    [
        (np.random.default_rng(0).uniform(size=(7, 2)), "at least 8"),
        (np.ones((20, 2)), "at least 8"),
        (np.full((20, 2), np.nan), "NaN or inf"),
        (np.vstack([_star_contour(50), [[np.inf, 0]]]), "NaN or inf"),
        (np.stack([np.linspace(0, 1, 20), np.linspace(0, 2, 20)], -1), "zero area"),
        (np.zeros((20, 3)), r"\(M, 2\)"),
        (np.zeros(20), r"\(M, 2\)"),
        ("abc", "numeric"),
    ],
)
def test_bad_contours(points: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Shape.from_points(points)


def test_self_intersecting_contour() -> None:
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    eight = np.stack([np.sin(2 * t) * (1 + 0.6 * (t < np.pi)), np.sin(t)], axis=-1)
    with pytest.raises(ValueError, match="intersects itself"):
        Shape.from_points(eight)


@pytest.mark.parametrize(
    ("n", "match"), [(0, ">= 1"), (-2, ">= 1"), (30, "contour points"), (2.5, "integer")]
)
def test_bad_harmonics(n: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Shape.from_points(_star_contour(40), n)


def test_bad_efd_coefficients() -> None:
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        Shape.from_efd(0, 0, np.ones((3, 3)))
    with pytest.raises(ValueError, match="NaN or inf"):
        Shape.from_efd(np.nan, 0, np.array([[1, 0, 0, 1.0]]))
    with pytest.raises(ValueError, match="a point"):
        Shape.from_efd(0, 0, np.zeros((2, 4)))
    with pytest.raises(ValueError, match="zero area"):
        Shape.from_efd(0, 0, np.array([[1.0, 0, 1.0, 0]]))
    with pytest.raises(ValueError, match="traverses"):
        Shape.from_efd(0, 0, np.array([[0, 0, 0, 0], [1.0, 0, 0, 1.0]]))


def test_unknown_names_list_the_known_ones() -> None:
    with pytest.raises(ValueError, match="known shapes: .*ellipse"):
        get_shape("dodecahedron")
    with pytest.raises(ValueError, match="unknown parameter"):
        get_shape("ellipse", radius=2)
    with pytest.raises(ValueError, match="neither a library shape"):
        load_shape("no_such_shape_or_file")
    with pytest.raises(ValueError, match="not found"):
        Shape.from_file("missing.csv")


@pytest.mark.parametrize("method", ["ip", "ip_gradient", "ip_and_gradient", "closest", "contains"])
def test_bad_query_points(method: str) -> None:
    shape = get_shape("ellipse")
    with pytest.raises(ValueError, match="NaN or inf"):
        getattr(shape, method)(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        getattr(shape, method)(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="NaN or inf"):
        shape.efd(np.array([np.inf]))


def test_ip_kernel_result_does_not_depend_on_batch_position() -> None:
    """A point's F and ∇F are bit-identical alone, in a block, in the scalar tail of a
    block, and on the threaded path (batched equals single)."""
    shape = get_shape("star")
    rng = np.random.default_rng(11)
    xy = rng.uniform(-2.0, 2.0, (20_000, 2))  # above PARALLEL_THRESHOLD: threads
    f_all, g_all = shape.ip_and_gradient(xy)
    for idx in (0, 63, 64, 70, 12_345, 19_999):
        f1, g1 = shape.ip_and_gradient(xy[idx : idx + 1])
        np.testing.assert_array_equal(f1[0], f_all[idx])
        np.testing.assert_array_equal(g1[0], g_all[idx])
    f_mid, g_mid = shape.ip_and_gradient(xy[5:105])  # other block boundaries
    np.testing.assert_array_equal(f_mid, f_all[5:105])
    np.testing.assert_array_equal(g_mid, g_all[5:105])


def test_generated_ip_module_is_up_to_date() -> None:
    """The committed unrolled kernel is exactly what the generator writes."""
    from formation_env.shapes.ip_codegen import generate, module_path

    with open(module_path(), encoding="utf-8") as fh:
        assert fh.read() == generate(), "run python -m formation_env.shapes.ip_codegen"


@pytest.mark.parametrize("m", [1, 5, 64])
def test_unrolled_ip_kernel_equals_the_generic_one_bit_for_bit(m: int) -> None:
    """Degree 14 takes the unrolled kernel; it must compute the generic kernel's arithmetic
    exactly (whole blocks, SIMD tails, single points), and both match numpy to round-off."""
    import numba

    from formation_env.shapes import kernels

    d = kernels.UNROLLED_SIZE

    centre, scale = np.array([0.1, -0.2]), 2.5

    @numba.njit
    def generic(xy, ip, f, g):
        kernels._block_generic(xy, ip, 0, xy.shape[0], f, g, kernels._new_scratch(d))

    rng = np.random.default_rng(m)
    for _ in range(3):
        c = np.triu(rng.normal(size=(d, d)))[:, ::-1]  # total degree ≤ d − 1, as an IP
        xy = rng.uniform(-3.0, 3.0, (m, 2))
        f_u, g_u = kernels.ip_and_gradient(xy, centre, scale, c)
        f_g, g_g = np.empty(m), np.empty((m, 2))
        generic(xy, kernels.ip_tables(centre, scale, c), f_g, g_g)
        np.testing.assert_array_equal(f_u, f_g)
        np.testing.assert_array_equal(g_u, g_g)
        f_n, g_n = ip_and_gradient_numpy(xy, centre, scale, c)
        size = np.abs(c).sum() * 3.0**d  # |T_k(u)| ≤ (2|u| + 1)^k bounds the terms
        np.testing.assert_allclose(f_u, f_n, rtol=0, atol=1e-14 * size)
        np.testing.assert_allclose(g_u, g_n, rtol=0, atol=1e-13 * size * d * d)
