"""Every batch takes the fused step: swarms on different shapes, desynchronised schedules
and resets of some swarms of a batch.

The fused step reads each swarm's tables through its slot in the core's shape bank
(:mod:`formation_env.core.shape_bank`), and a reset runs the same kernel on the swarms it
resets. Checked here against the numpy oracle (``tests/reference_core.py``) and single swarms,
bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation_env.config import TaskConfig
from formation_env.core import shape_bank
from formation_env.core.sim import FormationCore
from formation_env.shapes import get_shape
from formation_env.task import registry
from formation_env.task.schedule import FormationSchedule
from tests.reference_core import ReferenceCore, make_core, reduced_means

TOL = 1e-9
_NAMES = ("circle", "ellipse", "star", "heart")


def _library_sampler(rng: np.random.Generator):
    """A library shape per episode (cheap: the library's shapes are built once)."""
    return get_shape(_NAMES[int(rng.integers(len(_NAMES)))])


def _mixed(**changes) -> TaskConfig:
    return TaskConfig.from_kwargs(
        **{"n_robots": 5, "spacing": "even", "shape_sampler": _library_sampler, **changes}
    )


def _switching(**changes) -> TaskConfig:
    quick = FormationSchedule.from_pairs("ellipse", ((0.4, "star"), (0.9, "heart")))
    kw = {**registry.get_task("switch_v1").env_kwargs, "schedule": quick, **changes}
    return TaskConfig.from_kwargs(**kw)


def _moving(**changes) -> TaskConfig:
    return TaskConfig.from_kwargs(**{**registry.get_task("moving_v1").env_kwargs, **changes})


CONFIGS = {
    "mixed-shapes": _mixed,
    "mixed-shapes-point-v0": lambda: _mixed(spacing=None, dynamics="point"),
    "switch-desynchronised": _switching,
    "moving-desynchronised": _moving,
}
#: (step, swarms) of the resets inside the runs below: they desynchronise the batch
RESETS = {3: [1], 7: [0, 2], 11: [3]}


def _rng(b: int, k: int) -> np.random.Generator:
    return np.random.default_rng([b, k])


def _run(core: FormationCore, swarms: list[int], steps: int, seed: int) -> list[dict]:
    """Random actions; swarms ``swarms`` of the batch reset at the steps of RESETS (a core
    with one swarm resets as batch swarm ``swarms[0]`` does). Every step's state."""
    rng = np.random.default_rng(seed)
    n = len(swarms)
    core.reset([_rng(b, 0) for b in swarms])
    out = []
    for t in range(steps):
        actions = rng.uniform(-1.2, 1.2, (4, core.N, 2))[swarms]  # the batch's draws
        res = core.step(actions)
        rows = [i for i, b in enumerate(swarms) if b in RESETS.get(t, [])]
        if rows:
            gens = [_rng(swarms[i], t) if i in rows else _rng(99, 0) for i in range(n)]
            core.reset(gens, np.array(rows))
        out.append(
            {
                "obs": core.obs.copy(),
                "reward": core.reward.copy(),
                "step_reward": res.reward.copy(),
                "pose": core.pose.copy(),
                "curve_dist": core.curve_dist.copy(),
                "formed_run": core.formed_run.copy(),
                "min_pair": core.min_pair.copy(),
                "gap_error": core.gap_error.copy(),
                "means": core.swarm_means()[0].copy(),
                "slot_shapes": [core.shapes[i].name for i in range(n)],
            }
        )
    return out


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_batched_equals_single_bit_for_bit_through_resets_of_some_swarms(name: str) -> None:
    cfg = CONFIGS[name]()
    batch = _run(FormationCore(cfg, 4), [0, 1, 2, 3], 14, seed=5)
    assert FormationCore(cfg, 4).step_path == "fused"
    for b in range(4):
        single = _run(FormationCore(cfg, 1), [b], 14, seed=5)
        for t, (got, want) in enumerate(zip(batch, single)):
            for key, value in want.items():
                if key == "slot_shapes":
                    assert got[key][b] == value[0], (name, b, t)
                else:
                    np.testing.assert_array_equal(got[key][b], value[0], err_msg=f"{key} t={t}")


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_the_fused_path_equals_the_numpy_oracle_on_every_batch(name: str) -> None:
    cfg = CONFIGS[name]()
    fast = _run(FormationCore(cfg, 4), [0, 1, 2, 3], 14, seed=2)
    oracle = _run(ReferenceCore(cfg, 4), [0, 1, 2, 3], 14, seed=2)
    for t, (f, r) in enumerate(zip(fast, oracle)):
        for key in ("reward", "pose", "curve_dist", "gap_error", "min_pair"):
            np.testing.assert_allclose(f[key], r[key], rtol=TOL, atol=TOL, err_msg=f"{key} {t}")
        np.testing.assert_allclose(f["obs"], r["obs"], rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(f["formed_run"], r["formed_run"])
        assert f["slot_shapes"] == r["slot_shapes"]
    if name != "moving-desynchronised":  # the batch did mix shapes within one step
        assert any(len(set(step["slot_shapes"])) > 1 for step in fast)


@pytest.mark.parametrize("fast", [True, False])
def test_a_reset_of_some_swarms_counts_no_sample_for_the_others(fast: bool) -> None:
    """The success counters of a swarm move once per step of its own: a reset of another
    swarm of the batch leaves them alone (it once counted one more formed sample)."""
    core = make_core(_mixed(), 3, fast)
    core.reset([_rng(b, 0) for b in range(3)])
    for _ in range(3):
        core.step(np.zeros((3, 5, 2)))
    core.formed_run[:] = 5  # as if formed for 5 samples
    core.min_pair[:] = 0.25
    obs = core.obs.copy()
    core.reset([_rng(b, 1) for b in range(3)], np.array([1]))
    assert core.formed_run.tolist() == [5, 0, 5]
    assert core.min_pair[0] == 0.25 and core.min_pair[2] == 0.25
    np.testing.assert_array_equal(core.obs[[0, 2]], obs[[0, 2]])


def test_the_shape_bank_drops_the_shapes_no_swarm_uses(monkeypatch) -> None:
    monkeypatch.setattr(shape_bank, "SPARE_ENTRIES", 1)
    core = FormationCore(_mixed(), 1)
    seen = set()
    for k in range(12):
        core.reset([_rng(0, k)])
        core.step(np.zeros((1, 5, 2)))
        seen.add(core.shapes[0].name)
        assert len(core._bank) <= 1 + 1 + 1  # the batch, the spares, the newest
        want, _ = core.shapes[0].closest(core.pose[0, :, :2])
        np.testing.assert_allclose(core.curve_dist[0], _, rtol=1e-9, atol=1e-12)
        del want
    assert len(seen) >= 3


def test_a_pickled_core_rebuilds_its_bank_and_goes_on_identically() -> None:
    import pickle

    core = FormationCore(_mixed(), 3)
    core.reset([_rng(b, 0) for b in range(3)])
    core.step(np.zeros((3, 5, 2)))
    copy = pickle.loads(pickle.dumps(core))
    assert copy._bank is None
    action = np.random.default_rng(0).uniform(-1, 1, (3, 5, 2))
    a, b = core.step(action), copy.step(action)
    np.testing.assert_array_equal(a.obs, b.obs)
    np.testing.assert_array_equal(a.reward, b.reward)


@pytest.mark.parametrize("task", ["star6_v1", "star6chain_v1", "star6_v2"])
def test_the_compiled_formation_pass_equals_its_numpy_formulas(task: str) -> None:
    """The ring, link errors, ring observations, spacing terms, reward and per-robot
    formed flags of the core's compiled pass, against numpy written out here."""
    from formation_env.core.layout import OBS_INDEX
    from formation_env.rewards import SPACING_PRECISION_FRACTION

    cfg = TaskConfig.from_kwargs(**registry.get_task(task).env_kwargs)
    core = FormationCore(cfg, 3)
    core.reset([_rng(b, 0) for b in range(3)])
    rng = np.random.default_rng(4)
    for _ in range(6):
        core.step(rng.uniform(-1, 1, (3, core.N, 2)))
    arc = np.stack([core.shapes[b].arc_length(core.theta_c[b]) for b in range(3)])
    np.testing.assert_allclose(core.ring.arc, arc, rtol=0, atol=1e-12)
    order = np.argsort(core.ring.arc, axis=1, kind="stable")
    np.testing.assert_array_equal(core.ring.order, order)
    s = np.take_along_axis(core.ring.arc, order, axis=1)
    gaps = np.diff(np.concatenate([s, s[:, :1] + core._perimeter[:, None]], axis=1), axis=1)
    ahead = np.empty_like(gaps)
    np.put_along_axis(ahead, order, gaps, axis=1)
    np.testing.assert_allclose(core.ring.ahead, ahead, rtol=0, atol=1e-12)
    head = ahead == ahead.max(axis=1, keepdims=True)
    assert (core.ring.head <= head).all() and core.ring.head.sum(axis=1).tolist() == [1, 1, 1]
    want = core.desired_gap[:, None]
    err = np.abs(ahead - want)
    if cfg.spacing == "fixed":
        err = np.where(core.ring.head, 0.0, err)
    np.testing.assert_allclose(core.gap_error, err, rtol=0, atol=1e-12)
    tau = core.criterion.gap_limit(core.desired_gap)[:, None]
    bonus = np.exp(-core.gap_error / (SPACING_PRECISION_FRACTION * tau))
    np.testing.assert_allclose(core.terms["spacing_precision"], bonus, rtol=1e-15)
    np.testing.assert_array_equal(core.terms["spacing"], -core.gap_error)
    got, got_all = core.swarm_means()
    expect, expect_all = reduced_means(core)
    np.testing.assert_array_equal(got, expect)
    np.testing.assert_array_equal(got_all, expect_all)
    infos = core.formation_infos()
    np.testing.assert_allclose(infos["spacing_error"], core.gap_error.mean(-1), rtol=1e-14)
    assert core.formation_info(1)["spacing_error"] == infos["spacing_error"][1]
    w = cfg.rewards
    base = sum(w.as_dict()[k] * core.terms[k] for k in core.term_names[:-2])
    np.testing.assert_allclose(
        core.reward, base + w.spacing * -core.gap_error + w.spacing_precision * bonus, atol=1e-12
    )
    formed = (core.curve_dist <= core.criterion.curve_tolerance) & (core.gap_error <= tau)
    np.testing.assert_array_equal(core.in_formation(), formed)
    j = OBS_INDEX["ring_ahead_error"].start
    fields = np.stack([ahead - want, core.ring.behind - want, core.ring.head, core.ring.tail], -1)
    fields = np.clip(fields, core.obs_low[j : j + 4], core.obs_high[j : j + 4])
    np.testing.assert_allclose(core.obs[..., j : j + 4], fields.astype(np.float32), atol=1e-6)


def test_the_tabulated_poses_are_the_schedule_s_bit_for_bit() -> None:
    """``StepPoses`` returns what ``pose_at(k·dt)`` and ``index_at(k·dt)`` give, also for
    a batch whose step counts fall in different chunks, and keeps at most ``keep``."""
    from formation_env.task.schedule import POSE_CHUNK, StepPoses

    cfg = _moving()
    table = StepPoses(cfg.schedule, cfg.dt, keep=2)
    steps = np.array([0, 5, POSE_CHUNK - 1, POSE_CHUNK, 3 * POSE_CHUNK + 7, 5])
    pose, index, frame = table.at(steps)
    want = cfg.schedule.pose_at(steps * cfg.dt)
    for got, expect in zip(pose, want):
        np.testing.assert_array_equal(got, expect)
    np.testing.assert_array_equal(index, cfg.schedule.index_at(steps * cfg.dt))
    np.testing.assert_array_equal(frame[:, 4], want.scale)
    np.testing.assert_array_equal(frame[:, 2], np.cos(want.angle))
    assert len(table._chunks) <= 3  # the chunks of one call, then trimmed to keep
    lockstep, _, _ = table.at(np.full(4, 17))
    np.testing.assert_array_equal(
        lockstep.center, cfg.schedule.pose_at(np.full(4, 17 * cfg.dt)).center
    )


def test_a_reset_of_every_swarm_in_another_order_keeps_each_swarm_its_own() -> None:
    """``reset(rngs, index=[2, 0, 1])`` resets every swarm, each from its own generator:
    the result is that of the index in order (the kernel's rows follow the index)."""
    a = FormationCore(_mixed(), 3)
    b = FormationCore(_mixed(), 3)
    a.reset([_rng(s, 0) for s in range(3)], np.array([2, 0, 1]))
    b.reset([_rng(s, 0) for s in range(3)])
    np.testing.assert_array_equal(a.obs, b.obs)
    np.testing.assert_array_equal(a.pose, b.pose)
    assert [s.name for s in a.shapes] == [s.name for s in b.shapes]
