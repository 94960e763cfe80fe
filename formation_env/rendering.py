"""Frames and animations of a swarm: a small pygame rasteriser (imported lazily).

The environments draw through :class:`Renderer`: the target curve (the EFD, drawn once
per shape into a cached background), short trails, the neighbour springs and the robots
as oriented bodies (unicycles: a triangle pointing along the heading; points: a disc).
Drawing uses pygame's software surfaces, which need no display, so ``rgb_array`` works
headless; ``human`` opens a window. matplotlib is not used per frame: 512×512 with 50
robots renders at several hundred frames per second.

pygame, and imageio for the animations (with imageio-ffmpeg for MP4), are optional
dependencies: ``pip install -e ".[render]"`` in the repository checkout.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Renderer",
    "require_pygame",
    "save_gif",
    "save_video",
    "VIDEO_EXTENSIONS",
    "require_video_writer",
    "INSTALL_HINT",
]

INSTALL_HINT = (
    "rendering needs pygame, and imageio (+ imageio-ffmpeg for .mp4) for animations: "
    'pip install -e ".[render]" in the repository checkout'
)
#: animation formats :func:`save_video` writes, by file extension
VIDEO_EXTENSIONS: tuple[str, ...] = (".gif", ".mp4")

_BG = (250, 250, 247)
_GRID = (232, 232, 226)
_CURVE = (40, 40, 40)
_SPRING_OK = (60, 160, 90)
_SPRING_BAD = (215, 120, 60)
_PALETTE = np.array(
    [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ],
    dtype=np.int64,
)


def require_pygame() -> Any:
    """Import pygame or raise an ImportError that says how to install it."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as exc:  # depends on the installation
        raise ImportError(INSTALL_HINT) from exc
    return pygame


class Renderer:
    """Draws one swarm around one shape.

    Args:
        width: frame width in pixels.
        height: frame height in pixels.
        trail_length: number of past positions kept per robot for the trails.
        fps: frame rate of the ``human`` window.
    """

    def __init__(self, width: int = 512, height: int = 512, trail_length: int = 40, fps: int = 30):
        if width < 16 or height < 16:
            raise ValueError(f"frame must be at least 16x16 pixels, got {width}x{height}")
        self.pygame = require_pygame()
        self.width = int(width)
        self.height = int(height)
        self.trail_length = int(trail_length)
        self.fps = int(fps)
        self._surface = self.pygame.Surface((self.width, self.height))
        self._background: Any = None
        self._scene_key: Any = None
        self._center = np.zeros(2)
        self._ppu = 1.0  # pixels per world unit
        self._trail: NDArray[np.float64] | None = None  # (T, N, 2) ring buffer
        self._trail_len = 0
        self._trail_head = 0
        self._window: Any = None
        self._clock: Any = None

    # ------------------------------------------------------------------ scene
    def set_scene(
        self,
        shape: Any,
        spawn_low: Sequence[float],
        spawn_high: Sequence[float],
        extent: NDArray[np.float64] | None = None,
    ) -> None:
        """Fix the view (the spawn box and the curve) and draw the static background.

        ``extent``, points ``(M, 2)`` the view must also hold, is for a moving target
        (every pose of its curve): its background has no curve, and :meth:`draw` draws the
        present one (its ``curve`` argument).
        """
        key = (id(shape), tuple(spawn_low), tuple(spawn_high), extent is None)
        if key == self._scene_key and self._background is not None:
            return
        pg = self.pygame
        curve = np.asarray(shape.sample(720), dtype=np.float64)  # (M, 2)
        held = curve if extent is None else np.concatenate([curve, extent], axis=0)
        lo = np.minimum(held.min(axis=0), np.asarray(spawn_low, dtype=np.float64))
        hi = np.maximum(held.max(axis=0), np.asarray(spawn_high, dtype=np.float64))
        self._center = 0.5 * (lo + hi)
        half = 0.5 * float(np.max(hi - lo)) * 1.08
        self._ppu = 0.5 * min(self.width, self.height) / max(half, 1e-9)
        bg = pg.Surface((self.width, self.height))
        bg.fill(_BG)
        # grid at a round spacing
        step = 10.0 ** math.floor(math.log10(max(half, 1e-9)))
        hx, hy = 0.5 * self.width / self._ppu, 0.5 * self.height / self._ppu
        cx, cy = self._center
        for x in np.arange(math.ceil((cx - hx) / step), math.floor((cx + hx) / step) + 1) * step:
            px = self._to_px(np.array([x, cy]))[0]
            pg.draw.line(bg, _GRID, (px, 0), (px, self.height - 1))
        for y in np.arange(math.ceil((cy - hy) / step), math.floor((cy + hy) / step) + 1) * step:
            py = self._to_px(np.array([cx, y]))[1]
            pg.draw.line(bg, _GRID, (0, py), (self.width - 1, py))
        if extent is None:
            pts = self._to_px(curve)
            pg.draw.aalines(bg, _CURVE, True, pts.tolist())
            pg.draw.lines(bg, _CURVE, True, pts.tolist(), 2)
        self._background = bg
        self._scene_key = key

    def _to_px(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """World ``(..., 2)`` -> pixel coordinates ``(..., 2)`` (y up)."""
        out = np.empty_like(xy, dtype=np.float64)
        out[..., 0] = 0.5 * self.width + (xy[..., 0] - self._center[0]) * self._ppu
        out[..., 1] = 0.5 * self.height - (xy[..., 1] - self._center[1]) * self._ppu
        return out

    # ------------------------------------------------------------------ trails
    def reset_trails(self, pos: NDArray[np.float64]) -> None:
        """Forget the trails and start them at ``pos (N, 2)``."""
        n = pos.shape[0]
        self._trail = np.zeros((self.trail_length, n, 2))
        self._trail[0] = pos
        self._trail_len = 1
        self._trail_head = 0

    def push(self, pos: NDArray[np.float64]) -> None:
        """Append positions ``(N, 2)`` to the trails."""
        if self._trail is None or self._trail.shape[1] != pos.shape[0]:
            self.reset_trails(pos)
            return
        self._trail_head = (self._trail_head + 1) % self.trail_length
        self._trail[self._trail_head] = pos
        self._trail_len = min(self._trail_len + 1, self.trail_length)

    def _ordered_trail(self) -> NDArray[np.float64]:
        assert self._trail is not None
        k = self._trail_len
        idx = (self._trail_head - np.arange(k)[::-1]) % self.trail_length
        return self._trail[idx]  # (k, N, 2), oldest first

    # ------------------------------------------------------------------ drawing
    def draw(
        self,
        pose: NDArray[np.float64],
        nb_index: NDArray[np.integer],
        nb_mask: NDArray[np.bool_],
        nb_ok: NDArray[np.bool_] | None,
        radius: float,
        oriented: bool,
        curve: NDArray[np.float64] | None = None,
    ) -> Any:
        """Draw one frame into the internal surface and return the surface.

        Args:
            pose: ``(N, 3)`` x, y, heading.
            nb_index: ``(N, 2)`` neighbour indices.
            nb_mask: ``(N, 2)`` sensed neighbours (springs to draw).
            nb_ok: ``(N, 2)`` springs within tolerance (green) or not (orange); None = all ok.
            radius: robot body radius in world units.
            oriented: draw triangles along the heading (unicycles) instead of discs.
            curve: the present target curve ``(M, 2)`` of a moving or switching target
                (drawn over the background), or ``None``.
        """
        if self._background is None:
            raise RuntimeError("set_scene() before draw()")
        pg = self.pygame
        surf = self._surface
        surf.blit(self._background, (0, 0))
        if curve is not None:
            pts = self._to_px(np.asarray(curve, dtype=np.float64)).tolist()
            pg.draw.aalines(surf, _CURVE, True, pts)
            pg.draw.lines(surf, _CURVE, True, pts, 2)
        n = pose.shape[0]
        colors = _PALETTE[np.arange(n) % len(_PALETTE)]
        # trails
        if self._trail is not None and self._trail_len > 1 and self._trail.shape[1] == n:
            tr = self._to_px(self._ordered_trail())  # (k, N, 2)
            faded = (0.45 * colors + 0.55 * np.array(_BG)).astype(int)
            for i in range(n):
                pg.draw.lines(surf, tuple(faded[i]), False, tr[:, i].tolist(), 1)
        # springs
        px = self._to_px(pose[:, :2])  # (N, 2)
        ii, ss = np.nonzero(nb_mask)
        jj = nb_index[ii, ss]
        keep = ii < jj  # draw each mutual pair once; one-sided pairs too
        one_sided = ~nb_mask[jj].any(axis=1) | ~(nb_index[jj] == ii[:, None]).any(axis=1)
        keep = keep | one_sided
        ok = np.ones_like(ii, dtype=bool) if nb_ok is None else nb_ok[ii, ss]
        for a, b, good in zip(ii[keep].tolist(), jj[keep].tolist(), ok[keep].tolist()):
            pg.draw.line(
                surf, _SPRING_OK if good else _SPRING_BAD, px[a].tolist(), px[b].tolist(), 1
            )
        # bodies
        r_px = max(radius * self._ppu, 3.0, min(self.width, self.height) / 90.0)
        if oriented:
            th = pose[:, 2]
            c, s = np.cos(th)[:, None], np.sin(th)[:, None]
            local = np.array([[1.6, 0.0], [-1.0, 0.9], [-0.55, 0.0], [-1.0, -0.9]]) * r_px  # (4, 2)
            # pixel y points down: rotate by -θ in pixel space
            vx = px[:, None, 0] + c * local[None, :, 0] + s * local[None, :, 1]
            vy = px[:, None, 1] - s * local[None, :, 0] + c * local[None, :, 1]
            verts = np.stack([vx, vy], axis=-1)  # (N, 4, 2)
            for i in range(n):
                v = verts[i].tolist()
                pg.draw.polygon(surf, tuple(colors[i]), v)
                pg.draw.polygon(surf, (20, 20, 20), v, 1)
        else:
            for i in range(n):
                pg.draw.circle(surf, tuple(colors[i]), px[i].tolist(), r_px)
                pg.draw.circle(surf, (20, 20, 20), px[i].tolist(), r_px, 1)
        return surf

    def rgb_array(self, surface: Any | None = None) -> NDArray[np.uint8]:
        """The surface as an ``(H, W, 3)`` uint8 array (a copy)."""
        surf = self._surface if surface is None else surface
        arr = self.pygame.surfarray.array3d(surf)  # (W, H, 3)
        return np.ascontiguousarray(arr.transpose(1, 0, 2))

    def show(self, surface: Any | None = None) -> None:
        """Blit the surface to the ``human`` window (opened on first use)."""
        pg = self.pygame
        if self._window is None:
            pg.display.init()
            pg.display.set_caption("formation_env")
            self._window = pg.display.set_mode((self.width, self.height))
            self._clock = pg.time.Clock()
        pg.event.pump()
        self._window.blit(self._surface if surface is None else surface, (0, 0))
        pg.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        """Close the window, if any."""
        if self._window is not None:
            self.pygame.display.quit()
            self._window = None
            self._clock = None


def require_video_writer(path: str | os.PathLike[str]) -> Any:
    """Import the writer that ``path``'s extension needs, or raise an ImportError with the hint.

    Raises:
        ValueError: an extension other than those of :data:`VIDEO_EXTENSIONS`.
        ImportError: imageio (or, for ``.mp4``, imageio-ffmpeg) is not installed.
    """
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in VIDEO_EXTENSIONS:
        raise ValueError(
            f"cannot write an animation to {os.fspath(path)!r}: the extension must be one of "
            f"{', '.join(VIDEO_EXTENSIONS)}"
        )
    try:
        import imageio.v3 as iio

        if ext == ".mp4":
            import imageio_ffmpeg  # noqa: F401
    except ImportError as exc:
        raise ImportError(f"{INSTALL_HINT} ({exc})") from exc
    return iio


def save_video(
    frames: Sequence[NDArray[np.uint8]], path: str | os.PathLike[str], fps: int = 20
) -> None:
    """Write ``frames`` (each ``(H, W, 3)`` uint8) as a looping GIF or an H.264 MP4.

    The format follows the extension (:data:`VIDEO_EXTENSIONS`). imageio does the
    encoding: Pillow's GIF writer (its own palette per frame) and FFmpeg through
    imageio-ffmpeg for MP4 (yuv420p, so every player reads it).
    """
    iio = require_video_writer(path)
    if len(frames) == 0:
        raise ValueError("an animation needs at least one frame")
    if fps < 1:
        raise ValueError(f"fps must be >= 1, got {fps}")
    stack = np.stack([np.asarray(f, dtype=np.uint8) for f in frames])
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext == ".gif":
        duration = max(int(round(1000 / fps)), 20)  # ms; browsers clamp shorter frames
        iio.imwrite(path, stack, extension=".gif", plugin="pillow", duration=duration, loop=0)
    else:
        import imageio.v2 as iio2

        iio2.mimwrite(
            os.fspath(path),
            list(stack),
            format="FFMPEG",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=2,
        )


def save_gif(
    frames: Sequence[NDArray[np.uint8]], path: str | os.PathLike[str], fps: int = 20
) -> None:
    """Write ``frames`` (each ``(H, W, 3)`` uint8) as a looping GIF (see :func:`save_video`)."""
    if os.path.splitext(os.fspath(path))[1].lower() != ".gif":
        raise ValueError(f"save_gif writes .gif files, got {os.fspath(path)!r}")
    save_video(frames, path, fps=fps)
