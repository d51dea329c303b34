"""Height scan ahead of the robot, read from the course's grid (no ray casts).

The pattern lives in the robot's yaw frame (x ahead, y to the left, the base's roll and pitch ignored, as a
scan of the terrain rather than of the sensor), centred on the base's xy:

- ``pattern="line"``: points on the heading line from ``line_m[0]`` to ``line_m[1]`` ahead at
  ``resolution_m`` (default 0.0, 0.05, ..., 2.0 m: 41 points);
- ``pattern="grid"``: ``grid_shape`` = (along x, along y) points spanning ``grid_x_m`` x ``grid_y_m``
  (default 17 x 11 = 187 points, 0.1 m apart, 0.2 m behind to 1.4 m ahead, 0.5 m to each side), ordered
  x-major: ``scan.reshape(grid_shape)[i, j]`` is the i-th point ahead, j-th from the right.

A scan value is the terrain height at the point minus the base's z (m; about -0.96 under a standing H1 on
flat ground), clipped to +-``clip_m`` if set; heights are bilinear between grid vertices
(``Course.bilinear``).

Student options: ``noise_std_m`` adds independent Gaussian noise to every point of a measurement,
``offset_std_m`` one Gaussian offset shared by all points of a measurement (a per-scan bias, e.g. a base
height misestimate), and ``delay_steps`` k returns at each control step the measurement taken k steps
earlier (a ring buffer, filled with the first measurement at reset). Randomness comes only from the
generator handed to ``reset``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_tasks.checks import ConfigChecks
from sim_tasks.terrain.course import Course

SCAN_PATTERNS = ("line", "grid")


@dataclass(frozen=True)
class HeightScanConfig(ConfigChecks):
    """Scan pattern (m, in the yaw frame), noise and delay; validated on construction."""

    pattern: str = "grid"
    line_m: tuple[float, float] = (0.0, 2.0)
    resolution_m: float = 0.05
    grid_x_m: tuple[float, float] = (-0.2, 1.4)
    grid_y_m: tuple[float, float] = (-0.5, 0.5)
    grid_shape: tuple[int, int] = (17, 11)
    noise_std_m: float = 0.0
    offset_std_m: float = 0.0
    delay_steps: int = 0
    clip_m: float | None = None

    def __post_init__(self) -> None:
        if self.pattern not in SCAN_PATTERNS:
            raise ValueError(f"unknown scan pattern {self.pattern!r} (known: {', '.join(SCAN_PATTERNS)})")
        self.check_ranges("line_m", "grid_x_m", "grid_y_m")
        self.check_positive("resolution_m")
        if len(self.grid_shape) != 2 or min(self.grid_shape) < 1:
            raise ValueError(f"grid_shape must be two counts >= 1, got {self.grid_shape}")
        if self.noise_std_m < 0 or self.offset_std_m < 0:
            raise ValueError("noise_std_m and offset_std_m must be >= 0")
        self.check_at_least(0, "delay_steps")
        if self.clip_m is not None:
            self.check_positive("clip_m")

    def points(self) -> np.ndarray:
        """The pattern's points (N, 2) in the yaw frame (m)."""
        if self.pattern == "line":
            lo, hi = self.line_m
            n = int(math.floor((hi - lo) / self.resolution_m + 1e-9)) + 1
            xs = lo + np.arange(n) * self.resolution_m
            return np.stack([xs, np.zeros(n)], axis=1)
        gx = np.linspace(*self.grid_x_m, self.grid_shape[0])
        gy = np.linspace(*self.grid_y_m, self.grid_shape[1])
        px, py = np.meshgrid(gx, gy, indexing="ij")
        return np.stack([px.ravel(), py.ravel()], axis=1)


class HeightScanner:
    """Samples a course's height grid at a pattern around the base; truth (``scan``) or noisy and delayed.

    Lifecycle: ``reset(course, rng, base_pos, yaw)`` once per episode, then ``observe(base_pos, yaw)`` once
    per control step. ``scan`` reads the truth at any time and changes no state.
    """

    def __init__(self, config: HeightScanConfig | None = None) -> None:
        self.config = config or HeightScanConfig()
        self.points_body = self.config.points()
        self._pts_t = np.ascontiguousarray(self.points_body.T)
        # homogeneous pattern (x, y, 1): rotation, translation and scaling to grid cells in one product
        self._pts_h = np.vstack([self._pts_t, np.ones(len(self.points_body))])
        self._transform = np.empty((2, 3))
        self._course: Course | None = None
        self._rng: np.random.Generator | None = None
        self._buffer = np.zeros((self.config.delay_steps + 1, len(self.points_body)))
        self._head = 0

    @property
    def size(self) -> int:
        """Number of scan values."""
        return len(self.points_body)

    @property
    def course(self) -> Course:
        if self._course is None:
            raise RuntimeError("HeightScanner: call reset(course, rng, base_pos, yaw) first")
        return self._course

    def world_points(self, base_pos: np.ndarray, yaw: float) -> np.ndarray:
        """The pattern's points in the world (N, 2) for a base at ``base_pos`` heading ``yaw``."""
        c, s = math.cos(yaw), math.sin(yaw)
        return (np.array([[c, -s], [s, c]]) @ self._pts_t).T + np.asarray(base_pos[:2], dtype=float)

    def scan(self, base_pos: np.ndarray, yaw: float) -> np.ndarray:
        """True scan (N,): terrain height at each point minus ``base_pos[2]``, clipped if configured."""
        course = self.course
        inv = 1.0 / course.cell_m
        c, s = math.cos(yaw) * inv, math.sin(yaw) * inv
        ox, oy = (base_pos[0] - course.origin[0]) * inv, (base_pos[1] - course.origin[1]) * inv
        m = self._transform
        m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2] = c, -s, ox, s, c, oy
        f = np.dot(m, self._pts_h)
        out = course.bilinear_cells(f)
        out -= base_pos[2]
        if self.config.clip_m is not None:
            np.clip(out, -self.config.clip_m, self.config.clip_m, out=out)
        return out

    def _measure(self, base_pos: np.ndarray, yaw: float) -> np.ndarray:
        out = self.scan(base_pos, yaw)
        cfg = self.config
        if cfg.noise_std_m > 0 or cfg.offset_std_m > 0:
            assert self._rng is not None
            if cfg.noise_std_m > 0:
                out += self._rng.normal(0.0, cfg.noise_std_m, size=out.shape)
            if cfg.offset_std_m > 0:
                out += self._rng.normal(0.0, cfg.offset_std_m)
        return out

    def reset(self, course: Course, rng: np.random.Generator, base_pos: np.ndarray, yaw: float) -> np.ndarray:
        """Start an episode on ``course``: fill the delay buffer with one measurement and return it."""
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        self._course = course
        self._rng = rng
        first = self._measure(base_pos, yaw)
        self._buffer[:] = first
        self._head = 0
        return first.copy()

    def observe(self, base_pos: np.ndarray, yaw: float) -> np.ndarray:
        """One control step: take a measurement and return the one taken ``delay_steps`` steps ago."""
        if self._rng is None:
            raise RuntimeError("HeightScanner: call reset(course, rng, base_pos, yaw) first")
        n = len(self._buffer)
        self._head = (self._head + 1) % n
        self._buffer[self._head] = self._measure(base_pos, yaw)
        # The oldest slot is the next one to be written: k steps old for a buffer of k + 1.
        return self._buffer[(self._head + 1) % n].copy()

    # ----- save / restore (the env's get_state / set_state) -----
    def get_state(self) -> dict[str, np.ndarray | int]:
        """The delay buffer and its write position (the course and generator are the caller's)."""
        return {"buffer": self._buffer.copy(), "head": self._head}

    def set_state(self, state: dict[str, np.ndarray | int]) -> None:
        """Restore what ``get_state`` returned."""
        buffer = np.asarray(state["buffer"], dtype=float)
        if buffer.shape != self._buffer.shape:
            raise ValueError(f"scan buffer shape {buffer.shape} differs from {self._buffer.shape}")
        self._buffer[:] = buffer
        self._head = int(state["head"])  # type: ignore[arg-type]
