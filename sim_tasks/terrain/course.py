"""Seeded parkour courses: a numpy height grid along +x with the product's difficulty formulas.

World frame: the robot starts at the origin facing +x on flat ground at z = 0. A course is a flat start pad
(``start_back_m`` behind the origin, ``start_pad_m`` ahead of it), a run of obstacle segments, and a flat
end pad; it is ``width_m`` wide, centred on y = 0, and every obstacle but the stepping stones spans the
whole width (nothing to walk around). Beyond the grid there is no ground.

Difficulty formulas, d in [0, 1] (all lengths in m; every formula is monotone in d, so d = 1 bounds them):

| obstacle | parameters |
|---|---|
| gap | width 0.3 + 0.7 d, depth 0.5 + 1.5 d (floor below the ground), count 3 + floor(5 d) in a gaps course |
|     | (3 gaps up to d < 0.2, 4 from 0.2, ..., 8 at d = 1) |
| stones | square stones of side 0.8 - 0.4 d, 0.3 + 0.5 d apart (edge to edge, also from the platforms), |
|        | each stone's centre drawn uniformly within +-0.3 m of y = 0, tops at z = 0, over a pit as deep as |
|        | a gap (0.5 + 1.5 d) |
| box | a full-width box 0.2 + 0.6 d high with a ``box_length_m`` top: climb on, walk, climb off |
| stairs | ``stairs_steps`` steps up, a ``stairs_landing_m`` landing, as many steps down; rise |
|        | 0.05 + 0.15 d (5 cm at d = 0, 20 cm at d = 1), tread ``tread_m`` (0.3) |
| flat | ``flat_length_m`` of flat ground |

Every obstacle segment (not flat) starts with a run-up platform whose length is drawn uniformly from
``platform_m``; the ground after the last obstacle is the end pad.

Courses: ``gaps``, ``stones``, ``boxes``, ``stairs``, ``flat`` repeat one segment type ``segments`` times
(default: the gap-count formula for gaps, 2 runs of ``stones_per_segment`` stones, 3 boxes, 2 stair flights,
1 flat stretch). ``mixed`` reads the product's type mix 0.25 / 0.2 / 0.25 / 0.15 / 0.15 (gaps / stones /
boxes / stairs / flat) as each type's share of the segments of one course: with ``segments`` N (default 8)
the counts are N x mix rounded by largest remainder (8 -> 2 / 2 / 2 / 1 / 1, 20 -> 5 / 4 / 5 / 3 / 3) and
the order is shuffled by the generator; each mixed segment is one unit (one gap, one run of stones, one
box, one flight), all at the course's difficulty. The seeded draws are the segment order, the platform
lengths and the stones' lateral offsets; the obstacle sizes follow the formulas exactly.

Grid: ``heights[iy, ix]`` is the terrain height (m) at x = origin[0] + ix * cell_m, y = origin[1] + iy *
cell_m (rows along y, as a MuJoCo height field). Each vertex takes the height of the block it lies in; the
exact geometry is kept as axis-aligned blocks (``Course.blocks``), so widths measured on the grid match the
formulas to within one cell. ``grid_length_m`` fixes the grid's length for every course of a config (so a
task can rewrite one compiled height field per episode); a course longer than that is an error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_tasks.checks import ConfigChecks

#: course types (``TerrainConfig.terrain``)
TERRAIN_TYPES = ("gaps", "stones", "boxes", "stairs", "flat", "mixed")
#: segment types, in the order of ``TerrainConfig.mix``
SEGMENT_TYPES = ("gap", "stones", "box", "stairs", "flat")
#: the course type made of each segment type
_COURSE_OF_SEGMENT = {"gap": "gaps", "stones": "stones", "box": "boxes", "stairs": "stairs", "flat": "flat"}
#: the product's type mix: gaps / stones / boxes / stairs / flat
DEFAULT_MIX = (0.25, 0.2, 0.25, 0.15, 0.15)
#: block kinds; ``gap`` and ``pit`` floors are holes (no foothold)
BLOCK_KINDS = ("ground", "gap", "pit", "stone", "box", "step")
HOLE_KINDS = ("gap", "pit")
#: lateral range of a stepping stone's centre about y = 0 (m)
STONE_LATERAL_M = 0.3


# ----- the product's difficulty formulas (d in [0, 1]) -----
def gap_width_m(d: float) -> float:
    """Gap width along x (m): 0.3 + 0.7 d."""
    return 0.3 + 0.7 * d


def gap_depth_m(d: float) -> float:
    """Gap (and stone pit) depth below the ground (m): 0.5 + 1.5 d."""
    return 0.5 + 1.5 * d


def gap_count(d: float) -> int:
    """Gaps in a gaps course: 3 + floor(5 d) (the 1e-9 keeps 5 x 0.2 etc. from rounding down)."""
    return 3 + math.floor(5 * d + 1e-9)


def stone_size_m(d: float) -> float:
    """Side of a square stepping stone (m): 0.8 - 0.4 d."""
    return 0.8 - 0.4 * d


def stone_gap_m(d: float) -> float:
    """Free space between consecutive stones along x (m): 0.3 + 0.5 d."""
    return 0.3 + 0.5 * d


def box_height_m(d: float) -> float:
    """Box height above the ground (m): 0.2 + 0.6 d."""
    return 0.2 + 0.6 * d


def step_height_m(d: float) -> float:
    """Stair rise (m): 0.05 + 0.15 d."""
    return 0.05 + 0.15 * d


@dataclass(frozen=True)
class CourseLayout:
    """What the course holds (SI units): its type, difficulty and segment sizes. ``TerrainConfig`` adds the
    grid settings; a task that generates courses (``ParkourConfig``) carries these as its own options,
    under the same names."""

    terrain: str = "flat"
    difficulty: float = 0.0
    width_m: float = 4.0
    #: flat ground ahead of the origin before the first obstacle segment
    start_pad_m: float = 2.0
    #: flat ground after the last obstacle (at least; ``grid_length_m`` may lengthen it)
    end_pad_m: float = 2.0
    #: run-up platform before each obstacle, length drawn uniformly from this range
    platform_m: tuple[float, float] = (1.2, 2.0)
    #: number of segments; None: the course type's default (see the module docstring)
    segments: int | None = None
    stones_per_segment: int = 5
    box_length_m: float = 1.2
    stairs_steps: int = 4
    stairs_landing_m: float = 1.0
    tread_m: float = 0.3
    flat_length_m: float = 2.0
    #: shares of gap / stones / box / stairs / flat segments in a mixed course
    mix: tuple[float, float, float, float, float] = DEFAULT_MIX


@dataclass(frozen=True)
class TerrainConfig(CourseLayout, ConfigChecks):
    """What course to generate (SI units); validated on construction (ValueError, one line)."""

    #: grid spacing (m); 0.05 m resolves the narrowest feature (0.3 m) with six cells
    cell_m: float = 0.05
    #: flat ground behind the origin
    start_back_m: float = 1.0
    #: fixed grid length (m, from -start_back_m): every course of this config then has the same grid shape
    grid_length_m: float | None = None
    #: a height change larger than this between neighbouring vertices is an edge (``Course.edge_distance``)
    edge_step_m: float = 0.03

    def __post_init__(self) -> None:
        if self.terrain not in TERRAIN_TYPES:
            raise ValueError(f"unknown terrain type {self.terrain!r} (known: {', '.join(TERRAIN_TYPES)})")
        self.check_within("difficulty", 0, 1)
        self.check_within("cell_m", 0.02, 0.1)
        self.check_positive(
            "width_m", "start_pad_m", "end_pad_m", "box_length_m", "stairs_landing_m", "tread_m",
            "flat_length_m", "edge_step_m",
        )
        self.check_at_least(0, "start_back_m")
        lo, hi = self.platform_m
        if not 0 < lo <= hi:
            raise ValueError(f"platform_m must be (low, high) with 0 < low <= high, got {self.platform_m}")
        self.check_at_least(1, "stones_per_segment", "stairs_steps")
        if self.segments is not None:
            self.check_at_least(1, "segments")
        if len(self.mix) != len(SEGMENT_TYPES) or min(self.mix) < 0 or sum(self.mix) <= 0:
            raise ValueError(f"mix needs {len(SEGMENT_TYPES)} non-negative shares, not all 0, got {self.mix}")
        # Features narrower than two cells would vanish or alias on the grid.
        narrowest = min(self.feature_sizes_m().values())
        if narrowest < 2 * self.cell_m:
            name = min(self.feature_sizes_m(), key=self.feature_sizes_m().get)
            raise ValueError(f"{name} ({narrowest:.3f} m) is narrower than two cells of {self.cell_m} m")
        types = self.segment_counts()
        if types.get("stones") and STONE_LATERAL_M + stone_size_m(self.difficulty) / 2 > self.width_m / 2:
            raise ValueError(
                f"width_m {self.width_m} m is too narrow for stones offset +-{STONE_LATERAL_M} m "
                f"(needs >= {2 * STONE_LATERAL_M + stone_size_m(self.difficulty):.2f} m)"
            )
        if self.grid_length_m is not None and self.max_length_m() > self.grid_length_m:
            raise ValueError(
                f"a {self.terrain} course at difficulty {self.difficulty} can be {self.max_length_m():.2f} m "
                f"long, more than grid_length_m {self.grid_length_m} m"
            )

    # ----- derived sizes (no randomness) -----
    def feature_sizes_m(self) -> dict[str, float]:
        """The smallest lengths of the course types in use (m), for the grid-resolution check."""
        d = self.difficulty
        sizes = {"gap width": gap_width_m(d), "stone": stone_size_m(d), "stone gap": stone_gap_m(d),
                 "box_length_m": self.box_length_m, "tread_m": self.tread_m}
        used = {"gap": ("gap width",), "stones": ("stone", "stone gap"), "box": ("box_length_m",),
                "stairs": ("tread_m",), "flat": ()}
        keep = {k for t in self.segment_counts() for k in used[t]}
        return {k: v for k, v in sizes.items() if k in keep} or {"width_m": self.width_m}

    def segment_counts(self) -> dict[str, int]:
        """How many segments of each type the course has (types with zero left out)."""
        if self.terrain != "mixed":
            seg = {v: k for k, v in _COURSE_OF_SEGMENT.items()}[self.terrain]
            defaults = {"gaps": gap_count(self.difficulty), "stones": 2, "boxes": 3, "stairs": 2, "flat": 1}
            return {seg: self.segments if self.segments is not None else defaults[self.terrain]}
        n = self.segments if self.segments is not None else 8
        shares = np.asarray(self.mix, dtype=float) / float(sum(self.mix)) * n
        counts = np.floor(shares + 1e-9).astype(int)
        # Largest remainder; ties go to the type listed first in the mix.
        order = sorted(range(len(shares)), key=lambda i: (-(shares[i] - counts[i]), i))
        for i in order[: n - int(counts.sum())]:
            counts[i] += 1
        return {t: int(c) for t, c in zip(SEGMENT_TYPES, counts, strict=True) if c > 0}

    def obstacle_length_m(self, kind: str) -> float:
        """Length along x of one segment's obstacle (its run-up platform excluded)."""
        d = self.difficulty
        if kind == "gap":
            return gap_width_m(d)
        if kind == "stones":
            k = self.stones_per_segment
            return k * stone_size_m(d) + (k + 1) * stone_gap_m(d)
        if kind == "box":
            return self.box_length_m
        if kind == "stairs":
            return 2 * (self.stairs_steps - 1) * self.tread_m + self.stairs_landing_m
        if kind == "flat":
            return self.flat_length_m
        raise ValueError(f"unknown segment type {kind!r} (known: {', '.join(SEGMENT_TYPES)})")

    def max_length_m(self) -> float:
        """Longest course this config can produce (m, from -start_back_m to the end pad's end)."""
        total = self.start_back_m + self.start_pad_m + self.end_pad_m
        for kind, count in self.segment_counts().items():
            run_up = 0.0 if kind == "flat" else self.platform_m[1]
            total += count * (run_up + self.obstacle_length_m(kind))
        return total

    def max_blocks(self) -> int:
        """Most blocks a course of this config can have (before neighbours of one height merge)."""
        per = {"gap": 2, "stones": 2 + self.stones_per_segment, "box": 2, "stairs": 2 * self.stairs_steps + 1,
               "flat": 1}
        return 2 + sum(count * per[kind] for kind, count in self.segment_counts().items())

    def height_bounds_m(self) -> tuple[float, float]:
        """(lowest, highest) terrain height any course of this config's types can have at any difficulty.

        The formulas grow with d, so d = 1 bounds them; a task that raises the difficulty during training
        compiles its height field with these bounds and rewrites the data per episode.
        """
        types = self.segment_counts()
        low = -gap_depth_m(1.0) if ("gap" in types or "stones" in types) else 0.0
        high = 0.0
        if "box" in types:
            high = max(high, box_height_m(1.0))
        if "stairs" in types:
            high = max(high, self.stairs_steps * step_height_m(1.0))
        return low, high


@dataclass(frozen=True)
class Block:
    """An axis-aligned flat-topped rectangle of the course: x0..x1, y0..y1, top height ``top_z`` (m)."""

    x0: float
    x1: float
    y0: float
    y1: float
    top_z: float
    kind: str

    @property
    def is_hole(self) -> bool:
        return self.kind in HOLE_KINDS


@dataclass(frozen=True)
class Segment:
    """One piece of a course: type, x range, the obstacle's own x range and its parameters.

    ``kind`` is ``start`` / ``end`` for the pads, else a segment type. ``x_range`` covers the run-up platform
    and the obstacle; ``obstacle_x`` the obstacle alone (the gap, the pit, the box top, first riser to last
    riser, the flat stretch). ``params`` holds the obstacle's sizes (m): gap ``width_m``, ``depth_m``; stones
    ``stone_m``, ``gap_m``, ``depth_m``, ``count``; box ``height_m``, ``length_m``; stairs ``step_height_m``,
    ``tread_m``, ``steps``, ``top_height_m``, ``landing_m``; flat ``length_m``. ``stones`` lists the stones as
    (x0, x1, y0, y1).
    """

    kind: str
    x_range: tuple[float, float]
    obstacle_x: tuple[float, float]
    params: dict[str, float] = field(default_factory=dict)
    stones: tuple[tuple[float, float, float, float], ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """JSON-serializable description."""
        out: dict[str, Any] = {"kind": self.kind, "x_range": list(self.x_range),
                               "obstacle_x": list(self.obstacle_x), "params": dict(self.params)}
        if self.stones:
            out["stones"] = [list(s) for s in self.stones]
        return out


class Course:
    """A generated course: the height grid, its geometry as blocks, segment metadata and lookups.

    Lookups take world coordinates (m). ``heights_at`` interpolates bilinearly between the four grid
    vertices around a point (the surface MuJoCo's height field draws, up to its split of each cell into two
    triangles); points outside the grid read the nearest border vertex. ``is_hole`` and ``edge_distance``
    read the nearest vertex; outside the grid is a hole at distance 0 (there is no ground there).
    """

    def __init__(
        self,
        config: TerrainConfig,
        heights: np.ndarray,
        kinds: np.ndarray,
        origin: tuple[float, float],
        blocks: Sequence[Block],
        segments: Sequence[Segment],
    ) -> None:
        self.config = config
        self.heights = heights
        self.cell_m = float(config.cell_m)
        self.origin = (float(origin[0]), float(origin[1]))
        self.blocks = tuple(blocks)
        self.segments = tuple(segments)
        self._kinds = kinds
        self.hole_mask = np.zeros(kinds.shape, dtype=bool)
        for k in HOLE_KINDS:
            self.hole_mask |= kinds == BLOCK_KINDS.index(k)
        self.edge_mask = _edge_mask(heights, config.edge_step_m)
        self._edge_distance_grid: np.ndarray | None = None
        # Per cell, the bilinear coefficients (h00, h01 - h00, h10 - h00, h11 - h10 - h01 + h00), so that a
        # lookup is one gather of four neighbouring floats; a repeated last row and column give the border
        # vertices a cell of their own.
        hp = np.pad(heights, ((0, 1), (0, 1)), mode="edge")
        a = hp[:-1, :-1]
        cross = hp[1:, 1:] - hp[1:, :-1] - hp[:-1, 1:] + a
        coef = np.stack([a, hp[:-1, 1:] - a, hp[1:, :-1] - a, cross], axis=-1)
        self._coef = np.ascontiguousarray(coef.reshape(-1, 4))
        self._nx = heights.shape[1]
        self._upper = np.array([heights.shape[1] - 1, heights.shape[0] - 1], dtype=float)
        self._upper_col = self._upper[:, None]

    @property
    def edge_distance_grid(self) -> np.ndarray:
        """Per vertex, the distance (m) to the nearest edge vertex (computed on first use, then cached)."""
        if self._edge_distance_grid is None:
            self._edge_distance_grid = _distance_to_mask(self.edge_mask) * self.cell_m
        return self._edge_distance_grid

    # ----- shape -----
    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx): vertices along y and along x."""
        return self.heights.shape  # type: ignore[return-value]

    @property
    def x_limits(self) -> tuple[float, float]:
        return self.origin[0], self.origin[0] + (self.shape[1] - 1) * self.cell_m

    @property
    def y_limits(self) -> tuple[float, float]:
        return self.origin[1], self.origin[1] + (self.shape[0] - 1) * self.cell_m

    @property
    def end_x(self) -> float:
        """Where the end pad starts: reaching it is reaching the course's end."""
        return self.segments[-1].x_range[0]

    @property
    def length_m(self) -> float:
        return self.x_limits[1] - self.x_limits[0]

    # ----- lookups -----
    def heights_at(self, points: np.ndarray) -> np.ndarray:
        """Terrain heights (m) at world points ``(..., 2)`` (x, y); bilinear; shape ``points.shape[:-1]``."""
        pts = np.asarray(points, dtype=float)
        return self.bilinear(pts[..., 0], pts[..., 1])

    def height_at(self, x: float | np.ndarray, y: float | np.ndarray) -> float | np.ndarray:
        """Terrain height at (x, y) (scalars or broadcastable arrays); bilinear."""
        h = self.bilinear(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return float(h) if h.ndim == 0 else h

    def bilinear(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear heights at arrays of x and y (broadcast together)."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        f = np.stack([x, y])
        f -= np.reshape(self.origin, (2,) + (1,) * x.ndim)
        f *= 1.0 / self.cell_m
        return self.bilinear_cells(f)

    def bilinear_cells(self, f: np.ndarray) -> np.ndarray:
        """Bilinear heights at grid coordinates ``f`` (2, ...): (x, y) in cells from the origin (modified).

        The fast path of every height lookup (the scanner calls it directly): about a dozen array
        operations, no Python loop; points off the grid are clamped onto its border.
        """
        upper = self._upper_col if f.ndim == 2 else self._upper.reshape((2,) + (1,) * (f.ndim - 1))
        np.maximum(f, 0.0, out=f)
        np.minimum(f, upper, out=f)
        i = f.astype(np.intp)
        f -= i  # now the fractions within the cell
        cell = i[1] * self._nx
        cell += i[0]
        c = self._coef.take(cell, axis=0)  # (..., 4); take is several times faster than fancy indexing
        tx, ty = f[0], f[1]
        out = c[..., 3] * ty
        out += c[..., 1]
        out *= tx
        out += c[..., 0]
        out += c[..., 2] * ty
        return out

    def _nearest(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest vertex indices (clipped) and whether each point lies on the grid."""
        ny, nx = self.heights.shape
        fx = (x - self.origin[0]) / self.cell_m
        fy = (y - self.origin[1]) / self.cell_m
        inside = (fx >= -0.5) & (fx <= nx - 0.5) & (fy >= -0.5) & (fy <= ny - 0.5)
        ix = np.clip(np.rint(fx), 0, nx - 1).astype(np.intp)
        iy = np.clip(np.rint(fy), 0, ny - 1).astype(np.intp)
        return iy, ix, inside

    def is_hole(self, x: float | np.ndarray, y: float | np.ndarray) -> bool | np.ndarray:
        """True where the nearest vertex is a gap or pit floor, or the point is off the grid."""
        iy, ix, inside = self._nearest(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        out = self.hole_mask[iy, ix] | ~inside
        return bool(out) if out.ndim == 0 else out

    def edge_distance(self, x: float | np.ndarray, y: float | np.ndarray) -> float | np.ndarray:
        """Distance (m) from the nearest vertex to the nearest vertex beside a height step (> edge_step_m).

        Vertices on both sides of a step read 0, so the true distance to the step is this within one cell;
        the grid's outline counts as an edge, and points off the grid read 0.
        """
        iy, ix, inside = self._nearest(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        out = np.where(inside, self.edge_distance_grid[iy, ix], 0.0)
        return float(out) if out.ndim == 0 else out

    def segment_at(self, x: float) -> Segment:
        """The segment whose x range holds ``x`` (the pads before / after the course for x outside)."""
        for seg in self.segments:
            if x < seg.x_range[1]:
                return seg
        return self.segments[-1]

    def metadata(self) -> dict[str, Any]:
        """JSON-serializable description (config, grid shape, segments) to store with a dataset."""
        cfg = {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.config.__dict__.items()}
        return {"config": cfg, "cell_m": self.cell_m, "origin": list(self.origin), "shape": list(self.shape),
                "segments": [s.as_dict() for s in self.segments]}


def _edge_mask(heights: np.ndarray, step: float) -> np.ndarray:
    """Vertices with a 4-neighbour more than ``step`` higher or lower, plus the grid's outline."""
    mask = np.zeros(heights.shape, dtype=bool)
    dx = np.abs(np.diff(heights, axis=1)) > step
    dy = np.abs(np.diff(heights, axis=0)) > step
    mask[:, :-1] |= dx
    mask[:, 1:] |= dx
    mask[:-1, :] |= dy
    mask[1:, :] |= dy
    mask[0, :] = mask[-1, :] = mask[:, 0] = mask[:, -1] = True
    return mask


def _distance_to_mask(mask: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance (in cells) from every vertex to the nearest True vertex of ``mask``.

    Separable: the distance along each row first (vectorised sweeps), then the minimum over rows of
    dx^2 + dy^2, one pass per row offset (rows are few: the course's width in cells).
    """
    ny, nx = mask.shape
    cols = np.arange(nx)
    left = np.where(mask, cols, -(10**9))
    left = np.maximum.accumulate(left, axis=1)
    right = np.where(mask, cols, 10**9)
    right = np.minimum.accumulate(right[:, ::-1], axis=1)[:, ::-1]
    dx2 = np.minimum(cols - left, right - cols).astype(float) ** 2
    best = dx2.copy()
    # Rows dk apart add dk^2; once that exceeds every current best, farther rows cannot improve any.
    for dk in range(1, ny):
        if dk * dk >= best.max():
            break
        np.minimum(best[dk:], dx2[:-dk] + dk * dk, out=best[dk:])
        np.minimum(best[:-dk], dx2[dk:] + dk * dk, out=best[:-dk])
    return np.sqrt(best)


def _rng(rng: np.random.Generator | int) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise TypeError(f"rng must be a numpy Generator or an int seed, got {type(rng).__name__}")


def generate_course(config: TerrainConfig, rng: np.random.Generator | int) -> Course:
    """Generate one course of ``config`` with ``rng`` (a Generator, or an int seed for a fresh one)."""
    gen = _rng(rng)
    d = config.difficulty
    half_w = round(config.width_m / config.cell_m) * config.cell_m / 2
    counts = config.segment_counts()
    order = [kind for kind, n in counts.items() for _ in range(n)]
    if config.terrain == "mixed":
        order = [order[i] for i in gen.permutation(len(order))]

    # Full-width profile pieces (x0, x1, z, kind), in x order; stones are extra blocks over a pit.
    profile: list[tuple[float, float, float, str]] = []
    stones_blocks: list[Block] = []
    x_min = -config.start_back_m
    x = config.start_pad_m
    profile.append((x_min, x, 0.0, "ground"))
    segments = [Segment("start", (x_min, x), (x_min, x))]
    for kind in order:
        seg_start = x
        if kind != "flat":
            run_up = float(gen.uniform(*config.platform_m))
            profile.append((x, x + run_up, 0.0, "ground"))
            x += run_up
        ox0 = x
        stones: tuple[tuple[float, float, float, float], ...] = ()
        if kind == "gap":
            w, depth = gap_width_m(d), gap_depth_m(d)
            profile.append((x, x + w, -depth, "gap"))
            x += w
            params: dict[str, float] = {"width_m": w, "depth_m": depth}
        elif kind == "stones":
            s, g, depth, k = stone_size_m(d), stone_gap_m(d), gap_depth_m(d), config.stones_per_segment
            length = config.obstacle_length_m("stones")
            profile.append((x, x + length, -depth, "pit"))
            offsets = gen.uniform(-STONE_LATERAL_M, STONE_LATERAL_M, size=k)
            rects = []
            for i in range(k):
                sx0 = x + g + i * (s + g)
                yc = float(offsets[i])
                rects.append((sx0, sx0 + s, yc - s / 2, yc + s / 2))
                stones_blocks.append(Block(sx0, sx0 + s, yc - s / 2, yc + s / 2, 0.0, "stone"))
            stones = tuple(rects)
            x += length
            params = {"stone_m": s, "gap_m": g, "depth_m": depth, "count": k}
        elif kind == "box":
            h = box_height_m(d)
            profile.append((x, x + config.box_length_m, h, "box"))
            x += config.box_length_m
            params = {"height_m": h, "length_m": config.box_length_m}
        elif kind == "stairs":
            rise, tread, n = step_height_m(d), config.tread_m, config.stairs_steps
            for i in range(1, n):
                profile.append((x, x + tread, i * rise, "step"))
                x += tread
            profile.append((x, x + config.stairs_landing_m, n * rise, "step"))
            x += config.stairs_landing_m
            for i in range(n - 1, 0, -1):
                profile.append((x, x + tread, i * rise, "step"))
                x += tread
            params = {"step_height_m": rise, "tread_m": tread, "steps": n, "top_height_m": n * rise,
                      "landing_m": config.stairs_landing_m}
        else:  # flat
            profile.append((x, x + config.flat_length_m, 0.0, "ground"))
            x += config.flat_length_m
            params = {"length_m": config.flat_length_m}
        segments.append(Segment(kind, (seg_start, x), (ox0, x), params, stones))

    end = x + config.end_pad_m
    if config.grid_length_m is not None:
        end = x_min + config.grid_length_m
    nx = math.ceil((end - x_min) / config.cell_m - 1e-9) + 1
    end = x_min + (nx - 1) * config.cell_m  # the end pad runs to the grid's last vertex
    profile.append((x, end, 0.0, "ground"))
    segments.append(Segment("end", (x, end), (x, end)))

    # Merge neighbouring pieces of one height and kind (a flat segment after a platform): fewer boxes and
    # no seams between coplanar boxes.
    merged: list[list[Any]] = []
    for piece in profile:
        if merged and merged[-1][2] == piece[2] and merged[-1][3] == piece[3]:
            merged[-1][1] = piece[1]
        else:
            merged.append(list(piece))
    blocks = [Block(x0, x1, -half_w, half_w, z, kind) for x0, x1, z, kind in merged] + stones_blocks

    ny = round(2 * half_w / config.cell_m) + 1
    xs = x_min + np.arange(nx) * config.cell_m
    ys = -half_w + np.arange(ny) * config.cell_m
    heights = np.full((ny, nx), np.nan)
    kinds = np.zeros((ny, nx), dtype=np.int8)
    eps = 1e-9
    # Later blocks win: a vertex on the boundary of two pieces belongs to the later one, stones to the pit.
    for b in blocks:
        cx = (xs >= b.x0 - eps) & (xs <= b.x1 + eps)
        cy = (ys >= b.y0 - eps) & (ys <= b.y1 + eps)
        sel = np.ix_(cy, cx)
        heights[sel] = b.top_z
        kinds[sel] = BLOCK_KINDS.index(b.kind)
    if np.isnan(heights).any():  # pragma: no cover - the profile covers [x_min, end] by construction
        raise RuntimeError("course generation left grid vertices uncovered")
    return Course(config, heights, kinds, (x_min, -half_w), blocks, segments)
