"""Headless frames with numpy only (no display, no OpenGL) and an optional pygame window.

A ``Canvas`` maps a world rectangle (m) onto an ``(H, W, 3)`` uint8 image, y up. Scenes draw
planes (shaded half-planes), springs (lines), particles and the target (disks, rings) on a
static background that may show a force field.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.error import DependencyNotInstalled

BACKGROUND = (245, 245, 240)
GROUND = (190, 180, 160)
SPRING = (90, 90, 90)
PARTICLE = (40, 90, 200)
HEAD = (220, 110, 30)
TARGET = (30, 170, 60)


class Canvas:
    """World rectangle ``[x0, x1] x [y0, y1]`` (m) drawn into ``size = (W, H)`` pixels."""

    def __init__(self, bounds: tuple[float, float, float, float], size: tuple[int, int]) -> None:
        self.x0, self.x1, self.y0, self.y1 = (float(b) for b in bounds)
        self.w, self.h = size
        self.scale = self.w / (self.x1 - self.x0)  # pixels per metre
        self.background = np.empty((self.h, self.w, 3), dtype=np.uint8)
        self.background[:] = BACKGROUND
        self.frame = self.background.copy()
        # pixel centres in world coordinates
        self.px = self.x0 + (np.arange(self.w) + 0.5) / self.scale
        self.py = self.y1 - (np.arange(self.h) + 0.5) * (self.y1 - self.y0) / self.h

    def to_px(self, p: np.ndarray) -> tuple[float, float]:
        """World point (m) to pixel (column, row)."""
        return ((p[0] - self.x0) * self.scale,
                (self.y1 - p[1]) * self.h / (self.y1 - self.y0))

    def clear(self) -> None:
        self.frame[:] = self.background

    def half_plane(self, point: np.ndarray, normal: np.ndarray, color: tuple[int, ...],
                   img: np.ndarray | None = None) -> None:
        """Shade the solid side (x - point) . normal < 0 of a plane (2-D point and normal)."""
        img = self.frame if img is None else img
        side = ((self.px[None, :] - point[0]) * normal[0]
                + (self.py[:, None] - point[1]) * normal[1])
        img[side < 0] = color

    def disk(self, p: np.ndarray, r_px: float, color: tuple[int, ...], ring: float = 0.0) -> None:
        """A filled disk (or a ring of width ``ring`` pixels) of radius ``r_px`` at world ``p``."""
        cx, cy = self.to_px(p)
        if not (np.isfinite(cx) and np.isfinite(cy)):
            return
        c0, c1 = max(int(cx - r_px - 1), 0), min(int(cx + r_px + 2), self.w)
        r0, r1 = max(int(cy - r_px - 1), 0), min(int(cy + r_px + 2), self.h)
        if c0 >= c1 or r0 >= r1:
            return
        xx = np.arange(c0, c1) + 0.5 - cx
        yy = np.arange(r0, r1) + 0.5 - cy
        d2 = xx[None, :] ** 2 + yy[:, None] ** 2
        mask = d2 <= r_px * r_px
        if ring > 0.0:
            mask &= d2 >= (r_px - ring) ** 2
        self.frame[r0:r1, c0:c1][mask] = color

    def line(self, p: np.ndarray, q: np.ndarray, width: float, color: tuple[int, ...]) -> None:
        """A segment of ``width`` pixels between world points ``p`` and ``q``."""
        (ax, ay), (bx, by) = self.to_px(p), self.to_px(q)
        if not all(np.isfinite(v) for v in (ax, ay, bx, by)):
            return
        half = 0.5 * width + 1
        c0, c1 = max(int(min(ax, bx) - half), 0), min(int(max(ax, bx) + half + 1), self.w)
        r0, r1 = max(int(min(ay, by) - half), 0), min(int(max(ay, by) + half + 1), self.h)
        if c0 >= c1 or r0 >= r1:
            return
        xx = np.arange(c0, c1)[None, :] + 0.5 - ax
        yy = np.arange(r0, r1)[:, None] + 0.5 - ay
        dx, dy = bx - ax, by - ay
        L2 = dx * dx + dy * dy
        s = np.clip((xx * dx + yy * dy) / L2, 0.0, 1.0) if L2 > 0 else np.zeros_like(xx * yy)
        d2 = (xx - s * dx) ** 2 + (yy - s * dy) ** 2
        self.frame[r0:r1, c0:c1][d2 <= (0.5 * width) ** 2] = color


class Window:
    """A pygame window showing frames at ``fps`` (pygame imported here, lazily)."""

    def __init__(self, size: tuple[int, int], title: str) -> None:
        try:
            import pygame
        except ImportError as exc:
            raise DependencyNotInstalled(
                'pygame is not installed; render_mode="human" needs it: '
                'pip install "particle-gym[render]" (or pip install pygame)') from exc
        self.pygame: Any = pygame
        pygame.init()
        pygame.display.init()
        pygame.display.set_caption(title)
        self.screen = pygame.display.set_mode(size)
        self.clock = pygame.time.Clock()

    def show(self, frame: np.ndarray, fps: int) -> None:
        pg = self.pygame
        pg.event.pump()
        surf = pg.surfarray.make_surface(np.ascontiguousarray(frame.transpose(1, 0, 2)))
        self.screen.blit(surf, (0, 0))
        pg.display.flip()
        self.clock.tick(fps)

    def close(self) -> None:
        self.pygame.display.quit()
        self.pygame.quit()
