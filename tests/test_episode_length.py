"""The episode-length model (formation_env.task.episode_length): its shape, its refusals, its
agreement with the measurements it was fitted to, and the claim it exists for: within the
model's episode length the reference policy forms on shapes outside the library.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from formation_env.task import episode_length as el
from formation_env.task.episode_length import (
    EpisodeTask,
    default_episode_length,
    episode_task,
    time_to_formation,
)

_ROOT = Path(__file__).resolve().parents[1]
_FIT = _ROOT / "docs" / "data" / "episode_length_fit.json"
_SPACINGS = ("even", "fixed", None)
_DYNAMICS = ("unicycle", "point")


def _task(**changes) -> EpisodeTask:
    base = EpisodeTask(perimeter=6.0, n_robots=8, spacing="fixed", arrival_distance=2.6)
    return base._replace(**changes)


def test_the_controller_constants_are_the_reference_policys():
    """The model reads the controller's speeds; they must be the ones the policy runs."""
    from formation_env.control import ControllerParams

    p = ControllerParams()
    assert el.REF_SPEED_RATIO == pytest.approx(p.ref_v_max / p.v_max)
    assert el.PHASE2_OMEGA == p.omega
    assert el.RING_MAX_EXTRA == p.ring_max_extra
    assert el.RING_GAIN == p.ring_gain


def test_the_config_can_import_the_model_without_a_cycle_or_numba():
    """config.py imports formation_env.task.* already; the model must not import it back,
    nor load numba (building a config does not)."""
    import ast
    import subprocess
    import sys

    tree = ast.parse(Path(el.__file__).read_text(encoding="utf-8"))
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert "formation_env.config" not in imported
    code = (
        "import sys; import formation_env.task.episode_length as m; "
        "m.default_episode_length(m.EpisodeTask(6.0, 8, 'fixed', 2.6)); "
        "assert 'numba' not in sys.modules, 'numba was imported'"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("dynamics", _DYNAMICS)
@pytest.mark.parametrize("spacing", _SPACINGS)
def test_a_longer_curve_or_a_farther_spawn_never_shortens_the_episode(spacing, dynamics):
    times, lengths = [], []
    for p in np.linspace(3.0, 40.0, 38):
        t = _task(perimeter=float(p), spacing=spacing, dynamics=dynamics)
        times.append(time_to_formation(t))
        lengths.append(default_episode_length(t))
    assert np.all(np.diff(times) >= 0) and np.all(np.diff(lengths) >= 0)
    far = [time_to_formation(_task(arrival_distance=d, spacing=spacing, dynamics=dynamics))
           for d in np.linspace(0.0, 6.0, 13)]  # fmt: skip
    assert np.all(np.diff(far) >= 0)


@pytest.mark.parametrize("dynamics", _DYNAMICS)
@pytest.mark.parametrize("spacing", ["even", "fixed"])
def test_more_robots_never_shorten_the_episode(spacing, dynamics):
    """On a long enough curve, a larger ring or a longer chain takes at least as long."""
    times = [time_to_formation(_task(perimeter=12.0, n_robots=n, spacing=spacing,
                                     dynamics=dynamics)) for n in range(1, 80)]  # fmt: skip
    assert np.all(np.diff(times) >= 0)
    chain = [time_to_formation(_task(perimeter=12.0, d_des=d, dynamics=dynamics))
             for d in np.linspace(0.05, 0.15, 11)]  # fmt: skip
    assert np.all(np.diff(chain) >= 0)


@pytest.mark.parametrize("spacing", _SPACINGS)
def test_slower_robots_never_shorten_the_episode(spacing):
    times = [time_to_formation(_task(v_max=v, spacing=spacing)) for v in (4.0, 2.0, 1.0, 0.5, 0.2)]
    assert np.all(np.diff(times) >= 0)
    assert times[-1] > times[2]  # below the ring law's speed, the speed limit counts


@pytest.mark.parametrize("spacing", _SPACINGS)
@pytest.mark.parametrize("dt", [0.05, 0.02, 0.1])
def test_the_length_holds_the_model_time_and_the_success_window(spacing, dt):
    from formation_env.task.success import SUCCESS_WINDOW_SECONDS

    t = _task(spacing=spacing, dt=dt)
    steps = default_episode_length(t)
    assert steps % el.ROUND_STEPS == 0
    hold = 1 if spacing is None else math.ceil(SUCCESS_WINDOW_SECONDS / dt - 1e-9)
    assert steps * dt >= el.MARGIN * time_to_formation(t) + (hold - 1) * dt
    assert steps >= hold + math.ceil(el.MARGIN * time_to_formation(t) / dt - 1e-9)
    assert steps - el.ROUND_STEPS < hold + math.ceil(el.MARGIN * time_to_formation(t) / dt)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"perimeter": 0.0}, r"perimeter must be finite and > 0, got 0\.0"),
        ({"perimeter": -3.0}, r"perimeter .* got -3\.0"),
        ({"perimeter": math.nan}, r"perimeter .* got nan"),
        ({"perimeter": "6"}, r"perimeter must be a real number, got '6'"),
        ({"n_robots": 0}, r"n_robots must be an integer >= 1, got 0"),
        ({"n_robots": 2.5}, r"n_robots .* got 2\.5"),
        ({"n_robots": True}, r"n_robots .* got True"),
        ({"spacing": "ring"}, r"spacing must be one of \['even', 'fixed'\] or None, got 'ring'"),
        ({"dynamics": "car"}, r"dynamics must be one of \['unicycle', 'point'\], got 'car'"),
        ({"arrival_distance": -0.5}, r"arrival_distance must be finite and >= 0, got -0\.5"),
        ({"arrival_distance": math.inf}, r"arrival_distance .* got inf"),
        ({"d_des": 0.0}, r"d_des .* got 0\.0"),
        ({"v_max": -1.0}, r"v_max .* got -1\.0"),
        ({"dt": 0.0}, r"dt .* got 0\.0"),
        # a chain of 40 links of 0.2 = 7.8 cannot close on a curve of 6
        ({"n_robots": 40, "d_des": 0.2}, r"chain of 40 robots with d_des = 0\.2 is 7\.8 long"),
        # 300 robots evenly on P = 6 would be 0.02 apart, under the 0.03 they must keep
        ({"n_robots": 300, "spacing": "even"}, r"300 robots evenly .* perimeter 6"),
    ],
)
def test_impossible_tasks_are_refused_with_their_numbers(changes, match):
    with pytest.raises(ValueError, match=match):
        default_episode_length(_task(**changes))
    with pytest.raises(ValueError, match=match):
        time_to_formation(_task(**changes))


def test_a_single_robot_and_the_v0_task_need_no_phase_2_terms():
    one = time_to_formation(_task(n_robots=1, spacing="even"))
    assert one == pytest.approx(time_to_formation(_task(n_robots=2, spacing="even")), rel=0.2)
    v0 = _task(spacing=None)
    assert time_to_formation(v0) == time_to_formation(v0._replace(perimeter=30.0, n_robots=50))


def test_the_default_covers_every_measured_episode():
    """Every measured episode (the fit's and the held-out shapes') formed and held within
    the default (no simulation: the stored times)."""
    data = json.loads(_FIT.read_text(encoding="utf-8"))
    assert len(data["cells"]) >= 100 and len(data["holdout"]) >= 5
    short = []
    for c in data["cells"] + data["holdout"]:
        t = EpisodeTask(c["perimeter"], c["n_robots"], c["spacing"], c["arrival_distance"],
                        c["d_des"], c["v_max"], c["dynamics"], c["dt"])  # fmt: skip
        steps = default_episode_length(t)
        hold = 1 if c["spacing"] is None else math.ceil(5.0 / c["dt"] - 1e-9)
        for ttf in c["time_to_formation"]:
            if ttf is None or math.ceil(ttf / c["dt"] - 1e-9) + hold > steps:
                short.append((c["shape"], c["n_robots"], c["spacing"], c["dynamics"], ttf, steps))
    assert not short


def test_episode_task_reads_the_shape_and_the_spawn_region():
    from formation_env.shapes import get_shape

    circle = get_shape("circle")  # radius 1: the box's corners are 2.5·√2 − 1 away
    t = episode_task(circle, n_robots=6, spacing="even")
    assert t.perimeter == pytest.approx(2 * math.pi, rel=1e-6)
    assert t.arrival_distance == pytest.approx(2.5 * math.sqrt(2) - 1.0, rel=1e-6)
    inside = episode_task(circle, n_robots=6, spacing="even", spawn_low=(-0.5, -0.5),
                          spawn_high=(0.5, 0.5))  # fmt: skip
    assert inside.arrival_distance == pytest.approx(1.0, abs=1e-6)  # the centre is farthest
    fixed = episode_task(circle, n_robots=2, spacing=None, spawn_positions=[(3.0, 0.0), (0, 1.5)])
    assert fixed.arrival_distance == pytest.approx(2.0, rel=1e-6)


# ------------------------------------------------------------------ the claim, simulated
def _triangle():
    """A rounded triangle fitted from a point set (outside the library)."""
    from formation_env.shapes import Shape

    corners = 1.3 * np.array([[1.0, 0.0], [-0.5, 0.866], [-0.5, -0.866]])
    pts = np.concatenate([np.linspace(a, b, 200, endpoint=False)
                          for a, b in zip(corners, np.roll(corners, -1, axis=0))])  # fmt: skip
    return Shape.from_points(pts, 7, name="triangle")


def _outside_shapes():
    from formation_env.shapes import load_shape, random_shape

    return {
        "lake": load_shape(str(_ROOT / "docs" / "data" / "lake.csv")),
        "random102": random_shape(np.random.default_rng(102), n_harmonics=7),
        "triangle": _triangle(),
    }


_CLAIM = [("lake", 5), ("lake", 12), ("random102", 8), ("triangle", 6)]


@pytest.mark.parametrize("spacing", ["even", "fixed"])
@pytest.mark.parametrize(("name", "n"), _CLAIM, ids=[f"{s}-N{n}" for s, n in _CLAIM])
def test_the_reference_forms_within_the_default_on_shapes_outside_the_library(name, n, spacing):
    from formation_env.baselines.evaluate import evaluate
    from formation_env.shapes import list_shapes
    from formation_env.task.registry import V1_DEFAULTS

    assert name not in list_shapes()
    shape = _outside_shapes()[name]
    steps = default_episode_length(episode_task(shape, n_robots=n, spacing=spacing))
    kwargs = {**V1_DEFAULTS, "shape": shape, "n_robots": n, "spacing": spacing,
              "max_cycles": steps}  # fmt: skip
    res = evaluate("reference", kwargs, seeds=list(range(100, 106)), backend="batch")
    failed = [(e["seed"], e["time_to_formation"]) for e in res.episodes if not e["success"]]
    assert not failed, f"{steps} steps on {name} N={n} {spacing}: failed {failed}"
