"""The evaluation metrics on hand-built trajectories whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_env import metrics
from formation_env.baselines import metrics_extra as mx
from formation_env.baselines.evaluate import SUCCESS_DISTANCE, Rollout, episode_metrics, summarize
from formation_env.config import TaskConfig
from formation_env.shapes import get_shape

CIRCLE = get_shape("circle")  # unit circle around the origin


def _on_circle(angles, radius=1.0):
    a = np.asarray(angles, dtype=np.float64)
    return np.stack([radius * np.cos(a), radius * np.sin(a)], axis=-1)


def _rollout(pos, actions=None, rewards=None, dt=0.05):
    """A Rollout of B = 1 from positions (T+1, N, 2) on the unit circle."""
    pos = np.asarray(pos, dtype=np.float64)
    T1, N, _ = pos.shape
    poses = np.concatenate([pos, np.zeros((T1, N, 1))], axis=-1)[None]
    acts = np.zeros((1, T1 - 1, N, 2)) if actions is None else np.asarray(actions)[None]
    rew = np.zeros((1, T1 - 1, N)) if rewards is None else np.asarray(rewards)[None]
    dist = metrics.distance_to_curve(CIRCLE, poses[..., :2])
    formed = (dist <= SUCCESS_DISTANCE).all(axis=-1)  # the v0 criterion, as the core tests it
    return Rollout([0], np.arange(T1) * dt, poses, dist, acts, rew, [CIRCLE], formed)


def _config(n, **kw):
    return TaskConfig(shape="circle", n_robots=n, dynamics="point", **kw)


def test_distances_time_to_formation_and_success():
    # three robots spread at 120°; radius 1.5 -> 1.02 (k = 1, 2) -> 1.0; robot 2 leaves at
    # k = 3 and is back at k = 4: formation counts from the last time they all came within
    angles = np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    radii = np.array(
        [[1.5, 1.5, 1.5], [1.02, 1.02, 1.02], [1.0, 1.0, 1.0], [1.0, 1.0, 1.2], [1.0, 1.0, 1.04]]
    )
    pos = np.stack([_on_circle(angles) * r[:, None] for r in radii])  # (5, 3, 2)
    m, traces = episode_metrics(_rollout(pos), _config(3))
    assert m["final_mean_distance"][0] == pytest.approx(0.04 / 3, abs=1e-6)
    assert m["final_max_distance"][0] == pytest.approx(0.04, abs=1e-6)
    assert m["time_to_formation"][0] == pytest.approx(4 * 0.05)
    assert bool(m["formed"][0]) and bool(m["success"][0])
    assert traces["mean_distance"][0, 0] == pytest.approx(0.5, abs=1e-6)
    # robots 1.73 apart: neither spring is sensed (R = 0.5) -> saturated error R − d_des
    assert m["saturated_spring_error"][0] == pytest.approx(0.4)
    assert m["collisions"][0] == 0
    assert m["min_pair_distance"][0] == pytest.approx(np.sqrt(3.0), rel=1e-9)
    assert m["spacing_cv"][0] == pytest.approx(0.0, abs=1e-6)


def test_not_on_the_curve_at_the_end_is_no_formation():
    pos = np.stack([_on_circle([0.0, 2.0]) * r for r in (1.0, 1.0, 1.1)])  # (3, 2, 2)
    m, _ = episode_metrics(_rollout(pos), _config(2))
    assert not m["success"][0] and not m["formed"][0]
    assert math.isnan(m["time_to_formation"][0]) and math.isnan(m["saturated_spring_error"][0])
    assert m["final_max_distance"][0] == pytest.approx(0.1, abs=1e-6)


def test_clearance_breach_fails_success_and_collisions_count_contacts():
    # two robots on the curve; they touch (0.02 < 2·radius = 0.05) twice: 2 collisions,
    # closest approach 0.02 < 0.03 -> no success although both end on the curve
    gaps = np.array([0.5, 0.02, 0.02, 0.3, 0.04, 0.3])  # chord length between the two
    half = np.arcsin(gaps / 2.0)
    pos = np.stack([_on_circle([-h, h]) for h in half])  # (6, 2, 2)
    m, _ = episode_metrics(_rollout(pos), _config(2))
    assert m["collisions"][0] == 2
    assert m["min_pair_distance"][0] == pytest.approx(0.02, rel=1e-9)
    assert m["final_max_distance"][0] < 1e-9
    assert bool(m["formed"][0]) and not bool(m["success"][0])


def test_spring_error_is_the_saturated_mean_over_neighbour_slots():
    # three robots in a chain with spacings 0.1 and 0.14: robot 0 has
    # neighbours at 0.1 and 0.24 -> errors 0, 0.14; robot 1: 0.1, 0.14 -> 0, 0.04;
    # robot 2: 0.14, 0.24 -> 0.04, 0.14; mean of the six slots = 0.36 / 6
    pts = np.array([[0.0, 1.0], [0.1, 1.0], [0.24, 1.0]])  # on a line: exact distances
    pos = np.stack([pts, pts])  # (2, 3, 2)
    m, traces = episode_metrics(_rollout(pos), _config(3))
    assert traces["saturated_spring_error"][0, -1] == pytest.approx(0.36 / 6)
    assert m["final_saturated_spring_error"][0] == pytest.approx(0.36 / 6)


def test_effort_saturation_and_return():
    pos = np.stack([_on_circle([0.0, 1.0, 2.0])] * 3)  # (3, 3, 2): 2 steps
    actions = np.zeros((2, 3, 2))
    actions[0, 0] = [1.0, 0.0]  # saturated (unicycle channel at ±1; point speed 1)
    actions[1, 1] = [0.6, 0.8]  # point: |a| = 1 saturated; unicycle: not
    rewards = np.full((2, 3), -0.5)
    m, _ = episode_metrics(_rollout(pos, actions, rewards), _config(3))
    assert m["saturated_fraction"][0] == pytest.approx(2 / 6)  # point dynamics
    assert m["control_effort"][0] == pytest.approx((0.5 * 1.0 + 0.5 * 1.0) / 6)
    assert m["mean_return"][0] == pytest.approx(-1.0)
    a = actions[None]
    assert mx.saturated_fraction(a, "unicycle")[0] == pytest.approx(1 / 6)


def test_spacing_cv_known_gaps():
    pos = _on_circle([0.0, np.pi / 2])[None]  # gaps π/2 and 3π/2 -> CV = 0.5
    assert mx.spacing_cv(CIRCLE, pos)[0] == pytest.approx(0.5, rel=1e-4)
    assert math.isnan(mx.spacing_cv(CIRCLE, _on_circle([0.3])[None])[0])
    assert mx.arc_length(CIRCLE, np.pi) == pytest.approx(np.pi, rel=1e-6)


def test_settle_index_and_mean_from():
    ok = np.array(
        [[True, True, True], [False, True, True], [True, False, True], [True, True, False]]
    )
    np.testing.assert_array_equal(mx.settle_index(ok), [0, 1, 2, -1])
    series = np.array([[1.0, 2.0, 3.0]] * 4)
    np.testing.assert_allclose(mx.mean_from(series, mx.settle_index(ok)), [2.0, 2.5, 3.0, np.nan])


def test_confidence_intervals():
    m, lo, hi, n = mx.mean_ci([1.0, 2.0, 3.0, np.nan])
    assert (m, n) == (2.0, 3)
    assert hi - m == pytest.approx(4.302652729911275 / np.sqrt(3.0))
    assert m - lo == pytest.approx(hi - m)
    assert mx.mean_ci([5.0])[:3] == (5.0, 5.0, 5.0)
    assert math.isnan(mx.mean_ci([np.nan])[0])
    lo, hi = mx.wilson_interval(0, 50)
    assert lo == 0.0 and hi == pytest.approx(1.959964**2 / (50 + 1.959964**2), rel=1e-5)
    lo, hi = mx.wilson_interval(50, 50)
    assert hi == 1.0 and lo == pytest.approx(1 - 0.07135, abs=1e-4)
    with pytest.raises(ValueError, match="successes"):
        mx.wilson_interval(3, 2)
    assert mx.mean_ci([2.0, 2.0, 2.0])[:3] == (2.0, 2.0, 2.0)  # zero spread


# the values of the earlier closed-form implementation (Wilson's formula; mean ± t·sem)
WILSON_CASES = [
    (3, 10, 0.95, (0.10779126740630099, 0.6032218525388546)),
    (17, 20, 0.95, (0.6395811352592431, 0.9476312541037835)),
    (1, 1, 0.95, (0.20654931437723745, 1.0)),
    (7, 64, 0.9, (0.06039568338625667, 0.19004142557143622)),
    (0, 50, 0.9, (0.0, 0.051333185786270115)),
]


@pytest.mark.parametrize(("k", "n", "confidence", "expected"), WILSON_CASES)
def test_wilson_interval_is_scipys_and_the_closed_form(k, n, confidence, expected):
    from scipy import stats

    ci = stats.binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    assert mx.wilson_interval(k, n, confidence) == (ci.low, ci.high)
    np.testing.assert_allclose(mx.wilson_interval(k, n, confidence), expected, rtol=1e-14)


@pytest.mark.parametrize(
    ("values", "confidence", "expected"),
    [
        ([1.0, 2.0, 3.0, np.nan], 0.95, (2.0, -0.48413771175033027, 4.48413771175033, 3)),
        ([0.3, 0.1, 0.7, 0.2, 0.9], 0.95, (0.44, 0.01347440972038716, 0.866525590279613, 5)),
    ],
)
def test_mean_ci_is_scipys_t_interval_and_the_closed_form(values, confidence, expected):
    from scipy import stats

    m, lo, hi, n = mx.mean_ci(values, confidence)
    x = np.asarray(values)[np.isfinite(values)]
    assert (lo, hi) == stats.t.interval(confidence, n - 1, loc=x.mean(), scale=stats.sem(x))
    np.testing.assert_allclose((m, lo, hi, n), expected, rtol=1e-14)


def test_summarize_skips_undefined_values():
    eps = [
        {"success": True, "formed": True, **{k: 1.0 for k in _metric_keys()}},
        {"success": False, "formed": False, **{k: None for k in _metric_keys()}},
    ]
    s = summarize(eps)
    assert s["success_rate"] == 0.5 and s["n_formed"] == 1.0 and s["n_episodes"] == 2.0
    assert s["time_to_formation"] == 1.0
    assert 0.0 <= s["success_rate_ci_low"] < 0.5 < s["success_rate_ci_high"] <= 1.0


def _metric_keys():
    from formation_env.baselines.evaluate import METRICS

    return METRICS
