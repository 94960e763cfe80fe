"""Rendering, headless: PettingZoo's render_test, frames, speed, and the render CLI."""

from __future__ import annotations

import os
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np
import pytest
from pettingzoo.test import render_test

from formation_env.envs.pettingzoo_env import env, parallel_env

pytest.importorskip("pygame")


def test_pettingzoo_render_test():
    render_test(lambda render_mode=None: env(n_robots=6, render_mode=render_mode))
    render_test(lambda render_mode=None: env(n_robots=3, dynamics="point", render_mode=render_mode))


def test_rgb_array_frame_draws_curve_and_robots():
    e = parallel_env(n_robots=6, render_mode="rgb_array")
    e.reset(seed=0)
    frame = e.render()
    assert frame.shape == (512, 512, 3) and frame.dtype == np.uint8
    assert frame.flags["C_CONTIGUOUS"]
    background = np.array([250, 250, 247], dtype=np.uint8)
    ink = np.any(frame != background, axis=-1)
    assert 0.005 < ink.mean() < 0.5  # curve, grid and robots, not a blank or a filled frame
    for _ in range(5):
        e.step({a: np.array([1.0, 0.3]) for a in e.agents})
    frame2 = e.render()
    assert not np.array_equal(frame, frame2)  # robots moved, trails grew
    e.close()


def test_render_without_mode_warns_and_returns_none():
    e = parallel_env(n_robots=2)
    e.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert e.render() is None


def test_human_mode_returns_none_headless():
    e = parallel_env(n_robots=3, render_mode="human")
    e.reset(seed=0)
    e.step({a: np.zeros(2) for a in e.agents})
    assert e.render() is None
    e.close()


@pytest.mark.slow
def test_render_speed_50_robots():
    """≥ 30 frames/s at 512×512 with 50 robots (a generous margin for a busy machine)."""
    e = parallel_env(n_robots=50, render_mode="rgb_array")
    e.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(40):  # full trails
        e.step({a: rng.uniform(-1, 1, 2) for a in e.agents})
    e.render()
    n = 30
    t0 = time.perf_counter()
    for _ in range(n):
        e.render()
    fps = n / (time.perf_counter() - t0)
    assert fps >= 30.0, fps


def test_pickle_drops_the_renderer_and_keeps_working():
    import pickle

    e = parallel_env(n_robots=3, render_mode="rgb_array")
    e.reset(seed=0)
    e.render()
    clone = pickle.loads(pickle.dumps(e))
    assert clone.render().shape == (512, 512, 3)


def test_render_cli_writes_a_gif(tmp_path):
    from PIL import Image

    from formation_env.cli import main

    out = tmp_path / "anim.gif"
    rc = main(
        [
            "render",
            "--task",
            "ellipse5",
            "--out",
            str(out),
            "--steps",
            "12",
            "--frame-skip",
            "3",
            "--size",
            "96",
            "--policy",
            "random",
        ]
    )
    assert rc == 0 and out.exists()
    with Image.open(out) as im:
        assert im.size == (96, 96)
        assert getattr(im, "n_frames", 1) == 5
    assert main(["render", "--task", "nope", "--out", str(out)]) == 2  # one line (test_cli)
