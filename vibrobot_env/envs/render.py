"""Headless ``rgb_array`` rendering in plain numpy (no display, no extra dependency).

The top panel draws the two bodies, the spring between them and each rotor at its current
angle; the robot's centre scrolls so that it stays in view, with tick marks on the ground
every unit of length.  The bottom panel is a strip chart of the interval mean velocity
(blue) against the target (red).
"""

from __future__ import annotations

import math
from collections import deque
from itertools import pairwise
from typing import Any

import numpy as np

BACKGROUND = (250, 250, 247)
GROUND = (120, 110, 100)
BODY = (70, 90, 140)
SPRING = (60, 60, 60)
ROTOR = (200, 120, 30)
VELOCITY = (40, 90, 200)
TARGET = (210, 50, 50)
AXIS = (170, 170, 170)


class Renderer:
    """Draws frames of the robot and the velocity strip chart."""

    def __init__(self, cfg: dict[str, Any], v_top: float, rest_length: float | None = None):
        #: drawn spring length at zero deflection [units of l]: the spring's rest length (v1),
        #: or 6 l where the model has none (v0)
        self.rest_gap = 6.0 if rest_length is None else float(rest_length)
        self.width = int(cfg["width"])
        self.height = int(cfg["height"])
        self.history: deque[tuple[float, float]] = deque(maxlen=int(cfg["history"]))
        self.v_top = float(v_top)

    def clear(self) -> None:
        self.history.clear()

    def record(self, info: dict[str, Any]) -> None:
        self.history.append((info["mean_velocity"], info["target"]))

    # ------------------------------------------------------------------ primitives
    def _rect(self, img, x0, y0, x1, y1, color):
        h, w = img.shape[:2]
        x0, x1 = sorted((int(round(x0)), int(round(x1))))
        y0, y1 = sorted((int(round(y0)), int(round(y1))))
        # clip both ends to the image: a negative end would wrap around as a numpy slice
        img[min(max(y0, 0), h) : min(max(y1, 0), h), min(max(x0, 0), w) : min(max(x1, 0), w)] = color

    def _line(self, img, pts, color, thickness=2):
        h, w = img.shape[:2]
        pts = np.asarray(pts, dtype=float)
        for (xa, ya), (xb, yb) in pairwise(pts):
            n = int(max(abs(xb - xa), abs(yb - ya))) + 2
            xs = np.linspace(xa, xb, n)
            ys = np.linspace(ya, yb, n)
            for dx in range(-(thickness // 2), thickness - thickness // 2):
                for dy in range(-(thickness // 2), thickness - thickness // 2):
                    xi = np.round(xs + dx).astype(int)
                    yi = np.round(ys + dy).astype(int)
                    ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
                    img[yi[ok], xi[ok]] = color

    def _disc(self, img, cx, cy, r, color):
        h, w = img.shape[:2]
        y, x = np.ogrid[:h, :w]
        img[(x - cx) ** 2 + (y - cy) ** 2 <= r * r] = color

    # ------------------------------------------------------------------ frame
    def draw(self, state: np.ndarray, info: dict[str, Any] | None) -> np.ndarray:
        """One ``(height, width, 3)`` uint8 frame for ``state``."""
        img = np.empty((self.height, self.width, 3), dtype=np.uint8)
        img[:] = BACKGROUND
        top = int(self.height * 0.55)
        self._draw_robot(img, state, top)
        self._draw_chart(img, top + 8, self.height - 8)
        return img

    def _draw_robot(self, img, state, top):
        w = self.width
        x1, x2, phi1, phi2 = state[0], state[1], state[4], state[5]
        centre = 0.5 * (x1 + x2)
        rest_gap = self.rest_gap
        span = max(24.0, 2.4 * rest_gap)  # units of length in view: the spring and its swing
        scale = w / span  # pixels per unit of length
        ground_y = top - 12
        self._rect(img, 0, ground_y, w, ground_y + 3, GROUND)
        tick = 1 if span <= 30 else 5  # a tick every unit of length (every 5 in a wide view)
        first = math.floor((centre - span / 2) / tick) * tick
        for k in range(first, int(first + span + 2 * tick), tick):
            px = w / 2 + (k - centre) * scale
            big = k % (5 * tick) == 0
            self._rect(img, px - 1, ground_y + 3, px + 1, ground_y + (14 if big else 8), GROUND)
        size = max(2.2 * scale, 0.06 * w)
        bodies = []
        for xi, phi, side in ((x1, phi1, -1.0), (x2, phi2, 1.0)):
            px = w / 2 + (xi - centre + side * rest_gap / 2) * scale
            self._rect(img, px - size / 2, ground_y - size, px + size / 2, ground_y, BODY)
            cx, cy = px, ground_y - size / 2
            r = 0.38 * size
            tip = (cx + r * math.cos(phi), cy - r * math.sin(phi))
            self._line(img, [(cx, cy), tip], ROTOR, 3)
            self._disc(img, tip[0], tip[1], max(2, int(0.09 * size)), ROTOR)
            bodies.append(px)
        left, right = bodies[0] + size / 2, bodies[1] - size / 2
        n_coils = 10
        xs = np.linspace(left, right, 2 * n_coils + 1)
        ys = (
            ground_y
            - size / 2
            + np.where(np.arange(xs.size) % 2 == 0, 0.0, 0.18 * size)
            * np.where(np.arange(xs.size) % 4 == 1, 1.0, -1.0)
        )
        ys[0] = ys[-1] = ground_y - size / 2
        self._line(img, np.column_stack([xs, ys]), SPRING, 2)

    def _draw_chart(self, img, y0, y1):
        w = self.width
        self._rect(img, 8, y0, w - 8, y0 + 1, AXIS)
        self._rect(img, 8, y1 - 1, w - 8, y1, AXIS)
        mid = 0.5 * (y0 + y1)
        self._rect(img, 8, mid, w - 8, mid + 1, AXIS)
        if len(self.history) < 2:
            return
        hist = np.array(self.history)
        span = 1.1 * max(self.v_top, np.abs(hist).max())
        xs = np.linspace(8, w - 8, self.history.maxlen)[: len(hist)]
        for col, color in ((1, TARGET), (0, VELOCITY)):
            ys = mid - hist[:, col] / span * (y1 - y0) / 2
            self._line(img, np.column_stack([xs, ys]), color, 2)


class HumanWindow:
    """Shows ``rgb_array`` frames in a pygame window (``render_mode="human"``).

    pygame is optional (``pip install 'vibrobot[human]'``); without it the env refuses
    ``render_mode="human"`` when it is made, saying what to install.  Only pygame's display
    is initialised, and only when the first frame is shown (not its audio and other modules:
    on a headless machine those print driver errors); :meth:`close` quits the display only.
    A copy of the window (pickle, deepcopy) opens its own display when it shows a frame.
    """

    @staticmethod
    def require() -> Any:
        """The pygame module, or ``DependencyNotInstalled`` saying what to install."""
        try:
            import pygame
        except ImportError:
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled(
                "render_mode='human' needs pygame: pip install 'vibrobot[human]' (or pip "
                "install pygame); render_mode='rgb_array' needs nothing"
            ) from None
        return pygame

    def __init__(self, width: int, height: int, fps: int):
        self._pygame = self.require()
        self.size = (int(width), int(height))
        self.fps = int(fps)
        self._screen = None
        self._clock = None

    def show(self, frame: np.ndarray) -> None:
        """Display one frame (H, W, 3) and keep the window responsive, at most ``fps`` frames/s."""
        pg = self._pygame
        if self._screen is None:
            pg.display.init()
            pg.display.set_caption("VibroBot")
            self._screen = pg.display.set_mode(self.size)
            self._clock = pg.time.Clock()
        surface = pg.surfarray.make_surface(np.transpose(frame, (1, 0, 2)))
        self._screen.blit(surface, (0, 0))
        pg.event.pump()
        pg.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._screen is not None:
            self._pygame.display.quit()
            self._screen = None
            self._clock = None

    def __getstate__(self) -> dict[str, Any]:
        """Size and rate only: the pygame module and its surfaces cannot be copied."""
        return {"size": self.size, "fps": self.fps}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._pygame = self.require()
        self._screen = None
        self._clock = None
