"""Parkour terrain: course formulas measured on the grid, seeding, validation, lookups, MuJoCo geometry
(height field and boxes checked with mj_ray), and the height scanner (truth, yaw, noise, delay)."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from sim_tasks import terrain as tr
from sim_tasks.registry import EMBODIMENTS

DIFFICULTIES = (0.0, 0.5, 1.0)
CELL = 0.05


def test_package_exports_resolve():
    """Every name in ``sim_tasks.terrain.__all__`` is defined there and nothing public is left out."""
    missing = [name for name in tr.__all__ if not hasattr(tr, name)]
    assert not missing
    submodules = {"course", "geometry", "scan"}
    public = {name for name in vars(tr) if not name.startswith("_") and name not in submodules}
    assert public == set(tr.__all__)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of a 1-D boolean array."""
    padded = np.concatenate([[False], mask, [False]])
    change = np.flatnonzero(padded[1:] != padded[:-1])
    return list(zip(change[::2], change[1::2], strict=True))


def centre_row(course) -> np.ndarray:
    return course.heights[course.shape[0] // 2]


def xs(course) -> np.ndarray:
    return course.origin[0] + np.arange(course.shape[1]) * course.cell_m


# ----- formulas, measured on the grid -----
@pytest.mark.parametrize("d", DIFFICULTIES)
def test_gaps_follow_the_formulas(d):
    course = tr.generate_course(tr.TerrainConfig(terrain="gaps", difficulty=d), 0)
    row = centre_row(course)
    gaps = runs(row < -1e-9)
    assert len(gaps) == tr.gap_count(d) == 3 + math.floor(5 * d)
    for a, b in gaps:
        # vertices inside the gap: its width is (count) cells to within one cell
        assert abs((b - a) * CELL - tr.gap_width_m(d)) <= CELL + 1e-9
        assert row[a:b].min() == pytest.approx(-tr.gap_depth_m(d))
    # the whole width is cut: no way around a gap
    for a, _ in gaps:
        assert np.all(course.heights[:, a + 1] < 0)
    segs = [s for s in course.segments if s.kind == "gap"]
    assert [s.params["width_m"] for s in segs] == pytest.approx([0.3 + 0.7 * d] * len(segs))
    assert [s.params["depth_m"] for s in segs] == pytest.approx([0.5 + 1.5 * d] * len(segs))


def test_gap_count_steps_up_every_fifth_of_difficulty():
    assert [tr.gap_count(d) for d in (0.0, 0.19, 0.2, 0.4, 0.59, 0.6, 0.8, 1.0)] == [3, 3, 4, 5, 5, 6, 7, 8]


@pytest.mark.parametrize("d", DIFFICULTIES)
def test_stones_follow_the_formulas(d):
    course = tr.generate_course(tr.TerrainConfig(terrain="stones", difficulty=d), 3)
    x = xs(course)
    segs = [s for s in course.segments if s.kind == "stones"]
    assert len(segs) == 2
    offsets = []
    for seg in segs:
        assert seg.params["stone_m"] == pytest.approx(0.8 - 0.4 * d)
        assert seg.params["gap_m"] == pytest.approx(0.3 + 0.5 * d)
        x0, x1 = seg.obstacle_x
        cols = (x > x0 + 1e-9) & (x < x1 - 1e-9)
        sub = course.heights[:, cols]
        assert sub.min() == pytest.approx(-tr.gap_depth_m(d))  # the pit
        standing = (sub > -1e-9).any(axis=0)  # columns with a stone vertex
        stone_runs = runs(standing)
        assert len(stone_runs) == seg.params["count"] == 5
        lengths = np.array([b - a for a, b in stone_runs]) * CELL
        assert np.all(np.abs(lengths - tr.stone_size_m(d)) <= CELL + 1e-9)
        spaces = np.array([b[0] - a[1] for a, b in zip(stone_runs[:-1], stone_runs[1:], strict=True)]) * CELL
        assert np.all(np.abs(spaces - tr.stone_gap_m(d)) <= CELL + 1e-9)
        for sx0, sx1, sy0, sy1 in seg.stones:
            yc = (sy0 + sy1) / 2
            offsets.append(yc)
            assert abs(yc) <= 0.3 + 1e-9
            side = pytest.approx(tr.stone_size_m(d))
            assert sx1 - sx0 == side and sy1 - sy0 == side
            # the stone's lateral extent on the grid, along its centre column
            col = np.argmin(np.abs(x - (sx0 + sx1) / 2))
            on = runs(course.heights[:, col] > -1e-9)
            assert len(on) == 1
            width = (on[0][1] - on[0][0]) * CELL
            assert abs(width - tr.stone_size_m(d)) <= CELL + 1e-9
    assert np.std(offsets) > 0.05  # the lateral offsets are drawn, not all equal


@pytest.mark.parametrize("d", DIFFICULTIES)
def test_boxes_follow_the_formulas(d):
    course = tr.generate_course(tr.TerrainConfig(terrain="boxes", difficulty=d), 1)
    row = centre_row(course)
    boxes = runs(row > 1e-9)
    assert len(boxes) == 3
    for a, b in boxes:
        assert row[a:b] == pytest.approx(np.full(b - a, 0.2 + 0.6 * d))
        assert abs((b - a) * CELL - 1.2) <= CELL + 1e-9
        assert np.all(course.heights[:, a + 1] > 0)  # full width
    assert course.heights.max() == pytest.approx(tr.box_height_m(d))
    assert course.heights.min() == 0.0


@pytest.mark.parametrize("d", DIFFICULTIES)
def test_stairs_follow_the_formulas(d):
    cfg = tr.TerrainConfig(terrain="stairs", difficulty=d)
    course = tr.generate_course(cfg, 2)
    row = centre_row(course)
    rise = tr.step_height_m(d)
    assert rise == pytest.approx(0.05 + 0.15 * d)
    levels = np.unique(np.round(row, 9))
    assert levels == pytest.approx(rise * np.arange(cfg.stairs_steps + 1))
    risers = np.flatnonzero(np.abs(np.diff(row)) > 1e-9)
    # each flight: stairs_steps risers up and as many down; two flights
    assert len(risers) == 2 * 2 * cfg.stairs_steps
    assert np.abs(np.diff(row)[risers]) == pytest.approx(np.full(len(risers), rise))
    treads = np.diff(risers) * CELL
    # treads between risers of one direction are 0.3 m (to a cell); landings and platforms are longer
    short = treads[treads < 0.6]
    assert len(short) == 2 * 2 * (cfg.stairs_steps - 1)
    assert np.all(np.abs(short - cfg.tread_m) <= CELL + 1e-9)


def test_mixed_course_apportions_the_type_mix():
    for n, expected in ((8, {"gap": 2, "stones": 2, "box": 2, "stairs": 1, "flat": 1}),
                        (20, {"gap": 5, "stones": 4, "box": 5, "stairs": 3, "flat": 3})):
        cfg = tr.TerrainConfig(terrain="mixed", difficulty=0.3, segments=n)
        assert cfg.segment_counts() == expected
        course = tr.generate_course(cfg, 5)
        kinds = [s.kind for s in course.segments[1:-1]]
        assert {k: kinds.count(k) for k in set(kinds)} == expected
    orders = {tuple(s.kind for s in tr.generate_course(tr.TerrainConfig(terrain="mixed"), seed).segments)
              for seed in range(6)}
    assert len(orders) > 1  # the order is shuffled by the generator
    only_gaps = tr.TerrainConfig(terrain="mixed", segments=4, mix=(1, 0, 0, 0, 0))
    assert only_gaps.segment_counts() == {"gap": 4}


def test_segments_tile_the_course_and_the_grid_covers_it():
    course = tr.generate_course(tr.TerrainConfig(terrain="mixed", difficulty=0.7, segments=12), 9)
    ends = [s.x_range for s in course.segments]
    assert ends[0][0] == pytest.approx(-1.0) and ends[1][0] == pytest.approx(2.0)
    for (_, b), (a, _) in zip(ends[:-1], ends[1:], strict=True):
        assert a == pytest.approx(b)
    assert ends[-1][1] == pytest.approx(course.x_limits[1])
    assert course.end_x == ends[-1][0]
    assert course.y_limits == pytest.approx((-2.0, 2.0))
    assert course.segment_at(0.0).kind == "start" and course.segment_at(1e9).kind == "end"
    json.dumps(course.metadata())  # storable with a dataset


# ----- seeding -----
@pytest.mark.parametrize("terrain", ["gaps", "stones", "boxes", "stairs", "mixed"])
def test_same_seed_same_course_different_seeds_differ(terrain):
    cfg = tr.TerrainConfig(terrain=terrain, difficulty=0.4)
    a, b = tr.generate_course(cfg, 11), tr.generate_course(cfg, np.random.default_rng(11))
    assert np.array_equal(a.heights, b.heights) and a.metadata() == b.metadata()
    c = tr.generate_course(cfg, 12)
    assert a.metadata() != c.metadata()
    if a.shape == c.shape:
        assert not np.array_equal(a.heights, c.heights)


def test_fixed_grid_length_gives_one_shape_for_every_course():
    shapes = set()
    for d in (0.0, 0.3, 1.0):
        cfg = tr.TerrainConfig(terrain="gaps", difficulty=d, grid_length_m=40.0)
        for seed in range(3):
            course = tr.generate_course(cfg, seed)
            shapes.add(course.shape)
            assert course.x_limits[1] - course.x_limits[0] == pytest.approx(40.0)
    assert len(shapes) == 1


# ----- validation -----
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"terrain": "lava"}, "unknown terrain type 'lava'"),
        ({"difficulty": -0.1}, r"difficulty must be in \[0, 1\]"),
        ({"difficulty": 1.01}, r"difficulty must be in \[0, 1\]"),
        ({"difficulty": float("nan")}, r"difficulty must be in \[0, 1\]"),
        ({"cell_m": 0.2}, "cell_m"),
        ({"terrain": "gaps", "difficulty": 1.0, "grid_length_m": 20.0}, "more than grid_length_m"),
        ({"terrain": "stones", "width_m": 1.0}, "too narrow for stones"),
        ({"terrain": "stairs", "tread_m": 0.05}, "narrower than two cells"),
        ({"platform_m": (2.0, 1.0)}, "platform_m"),
        ({"terrain": "mixed", "mix": (0, 0, 0, 0, 0)}, "mix"),
        ({"segments": 0}, "segments"),
    ],
)
def test_bad_configs_raise_one_line_errors(kwargs, match):
    with pytest.raises(ValueError, match=match) as err:
        tr.TerrainConfig(**kwargs)
    assert "\n" not in str(err.value)


def test_generate_course_rejects_a_non_generator():
    with pytest.raises(TypeError, match="Generator or an int seed"):
        tr.generate_course(tr.TerrainConfig(), "seed")  # type: ignore[arg-type]


# ----- lookups -----
def test_height_lookups_holes_and_edge_distances():
    course = tr.generate_course(tr.TerrainConfig(terrain="gaps", difficulty=0.5), 4)
    ny, nx = course.shape
    rng = np.random.default_rng(0)
    iy, ix = rng.integers(0, ny, 50), rng.integers(0, nx, 50)
    vx, vy = course.origin[0] + ix * CELL, course.origin[1] + iy * CELL
    assert course.height_at(vx, vy) == pytest.approx(course.heights[iy, ix])
    assert course.heights_at(np.stack([vx, vy], axis=-1)).shape == (50,)
    # bilinear: halfway between two vertices of different height
    gap = next(s for s in course.segments if s.kind == "gap")
    x0 = gap.obstacle_x[0]
    i_in = math.ceil((x0 - course.origin[0]) / CELL - 1e-9)
    xa, xb = course.origin[0] + (i_in - 1) * CELL, course.origin[0] + i_in * CELL
    mid = course.height_at((xa + xb) / 2, 0.0)
    assert mid == pytest.approx((course.height_at(xa, 0.0) + course.height_at(xb, 0.0)) / 2)
    assert isinstance(course.height_at(0.0, 0.0), float)
    # off the grid: the border value
    assert course.height_at(-50.0, 0.0) == 0.0
    # holes
    gx = (gap.obstacle_x[0] + gap.obstacle_x[1]) / 2
    assert course.is_hole(gx, 0.3) and not course.is_hole(0.0, 0.0) and course.is_hole(0.0, 5.0)
    assert course.is_hole(np.array([gx, 0.0]), np.array([0.0, 0.0])).tolist() == [True, False]
    # edge distance: about the distance to the gap's near edge before it, 0 at the edge
    assert course.edge_distance(x0 - 0.5, 0.0) == pytest.approx(0.5, abs=CELL)
    assert course.edge_distance(x0, 0.0) <= CELL
    assert course.edge_distance(0.0, 1.7) == pytest.approx(0.3, abs=CELL)  # the course's side
    assert course.edge_distance(0.0, 9.0) == 0.0


# ----- MuJoCo geometry -----
def ray_heights(model: mujoco.MjModel, data: mujoco.MjData, pts: np.ndarray, top: float = 5.0) -> np.ndarray:
    out = np.empty(len(pts))
    gid = np.zeros(1, dtype=np.int32)
    down = np.array([0.0, 0.0, -1.0])
    for i, (x, y) in enumerate(pts):
        dist = mujoco.mj_ray(model, data, np.array([x, y, top]), down, None, 1, -1, gid)
        out[i] = top - dist if dist >= 0 else np.nan
    return out


def compiled(course, mode: str, **kwargs) -> tuple[mujoco.MjModel, mujoco.MjData, list[str]]:
    spec = mujoco.MjSpec()
    names = tr.attach_course(spec, course, mode, **kwargs)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data, names


@pytest.mark.parametrize("terrain", ["gaps", "stones", "boxes", "stairs"])
def test_hfield_heights_match_the_grid(terrain):
    course = tr.generate_course(tr.TerrainConfig(terrain=terrain, difficulty=0.6), 7)
    model, data, names = compiled(course, "hfield")
    assert names == ["terrain"] and tr.terrain_geom_ids(model).tolist() == [model.geom("terrain").id]
    ny, nx = course.shape
    rng = np.random.default_rng(1)
    # at vertices: exact (float32 data)
    iy, ix = rng.integers(1, ny - 1, 300), rng.integers(1, nx - 1, 300)
    pts = np.stack([course.origin[0] + ix * CELL, course.origin[1] + iy * CELL], axis=1)
    assert np.abs(ray_heights(model, data, pts) - course.heights[iy, ix]).max() < 1e-5
    # anywhere: flat cells exact; cells across an edge lie between their corners' heights
    lo, hi = course.x_limits
    pts = np.stack([rng.uniform(lo + CELL, hi - CELL, 2000), rng.uniform(-1.9, 1.9, 2000)], axis=1)
    ray = ray_heights(model, data, pts)
    f = (pts - np.array(course.origin)) / CELL
    i = np.floor(f).astype(int)
    corners = np.stack([course.heights[i[:, 1] + a, i[:, 0] + b] for a in (0, 1) for b in (0, 1)], axis=1)
    flat = np.ptp(corners, axis=1) < 1e-9
    assert flat.mean() > 0.5
    assert np.abs(ray[flat] - course.heights_at(pts[flat])).max() < 1e-5
    assert np.all(ray[~flat] >= corners[~flat].min(axis=1) - 1e-5)
    assert np.all(ray[~flat] <= corners[~flat].max(axis=1) + 1e-5)
    # and every ray is within one cell (in x and y) of a grid height equal to it
    near = np.full(len(pts), False)
    for dx in (-CELL, 0.0, CELL):
        for dy in (-CELL, 0.0, CELL):
            near |= np.abs(course.heights_at(pts + [dx, dy]) - ray) < 1e-4
    assert near[~flat].mean() > 0.9 and near[flat].all()


def test_boxes_mode_is_the_exact_block_geometry():
    course = tr.generate_course(tr.TerrainConfig(terrain="stones", difficulty=0.5), 2)
    model, data, names = compiled(course, "boxes")
    assert names == [f"terrain_box_{i}" for i in range(len(course.blocks))]
    assert len(tr.terrain_geom_ids(model)) == len(course.blocks)
    rng = np.random.default_rng(3)
    lo, hi = course.x_limits
    pts = np.stack([rng.uniform(lo, hi, 1000), rng.uniform(-1.95, 1.95, 1000)], axis=1)
    ray = ray_heights(model, data, pts)
    assert np.abs(ray - block_tops(course, pts)).max() < 1e-6  # exact: the highest block over each point
    # the grid agrees away from edges
    away = course.edge_distance(pts[:, 0], pts[:, 1]) > 2 * CELL
    assert np.abs(ray[away] - course.heights_at(pts[away])).max() < 1e-9


def test_update_hfield_swaps_courses_in_a_compiled_model():
    base = tr.TerrainConfig(terrain="mixed", difficulty=1.0, grid_length_m=60.0)
    z_range = base.height_bounds_m()
    assert z_range == pytest.approx((-2.0, 0.8))
    first = tr.generate_course(base, 0)
    model, data, _ = compiled(first, "hfield", z_range=z_range)
    tr.update_hfield(model, first)  # the course spans z_range here, but the call is always safe
    easy = tr.generate_course(tr.TerrainConfig(terrain="mixed", difficulty=0.2, grid_length_m=60.0), 1)
    assert easy.shape == first.shape and easy.heights.min() > z_range[0]
    tr.update_hfield(model, easy)
    rng = np.random.default_rng(0)
    iy, ix = rng.integers(1, easy.shape[0] - 1, 200), rng.integers(1, easy.shape[1] - 1, 200)
    pts = np.stack([easy.origin[0] + ix * CELL, easy.origin[1] + iy * CELL], axis=1)
    assert np.abs(ray_heights(model, data, pts) - easy.heights[iy, ix]).max() < 1e-5
    with pytest.raises(ValueError, match="differs from the compiled"):
        tr.update_hfield(model, tr.generate_course(tr.TerrainConfig(terrain="gaps"), 0))
    with pytest.raises(ValueError, match="unknown terrain mode"):
        tr.attach_course(mujoco.MjSpec(), easy, "mesh")


def block_tops(course, pts: np.ndarray) -> np.ndarray:
    """The exact terrain height at points: the highest block over each."""
    tops = np.full(len(pts), -np.inf)
    for b in course.blocks:
        inside = (pts[:, 0] >= b.x0) & (pts[:, 0] <= b.x1) & (pts[:, 1] >= b.y0) & (pts[:, 1] <= b.y1)
        tops[inside] = np.maximum(tops[inside], b.top_z)
    return tops


def drop_probe(spec: mujoco.MjSpec, xy: tuple[float, float], z: float) -> tuple:
    """Add a two-geom free body (its collisions go through the midphase) above ``xy``; compile."""
    body = spec.worldbody.add_body(name="probe", pos=[xy[0], xy[1], z])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.08, 0.06, 0.03], mass=1.0)
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.03, 0, 0], pos=[0, 0, 0.05], mass=0.1)
    model = spec.compile()
    data = mujoco.MjData(model)
    return model, data


def test_box_pool_takes_a_new_course_like_a_fresh_model():
    hardest = tr.TerrainConfig(terrain="mixed", difficulty=1.0)
    easy = tr.generate_course(tr.TerrainConfig(terrain="mixed", difficulty=0.3), 5)
    assert len(tr.generate_course(hardest, 0).blocks) <= hardest.max_blocks()
    assert len(easy.blocks) <= hardest.max_blocks()
    # Compile the pool from a flat course: every box but the first starts as a tiny spare far below, so
    # collisions with the new course work only if the update moved and resized its bounding volumes too.
    flat = tr.generate_course(tr.TerrainConfig(terrain="flat"), 0)
    spec = mujoco.MjSpec()
    names = tr.attach_course(spec, flat, "boxes", max_boxes=hardest.max_blocks())
    assert len(names) == hardest.max_blocks()
    i_box, box = next((i, b) for i, b in enumerate(easy.blocks) if b.kind == "box")
    assert i_box > 0
    xy = ((box.x0 + box.x1) / 2, 0.3)
    pool, pool_data = drop_probe(spec, xy, box.top_z + 0.3)
    tr.update_boxes(pool, easy)
    mujoco.mj_forward(pool, pool_data)
    rng = np.random.default_rng(2)
    lo, hi = easy.x_limits
    pts = np.stack([rng.uniform(lo, hi, 500), rng.uniform(-1.95, 1.95, 500)], axis=1)
    assert np.abs(ray_heights(pool, pool_data, pts) - block_tops(easy, pts)).max() < 1e-6
    fresh_spec = mujoco.MjSpec()
    tr.attach_course(fresh_spec, easy, "boxes")
    fresh, fresh_data = drop_probe(fresh_spec, xy, box.top_z + 0.3)
    for model, data in ((pool, pool_data), (fresh, fresh_data)):
        for _ in range(600):
            mujoco.mj_step(model, data)
    # the probe lands on the moved box exactly as on a model compiled for this course
    assert pool_data.qpos[2] == pytest.approx(box.top_z + 0.03, abs=2e-3)
    assert pool_data.qpos[:3] == pytest.approx(fresh_data.qpos[:3], abs=1e-6)
    with pytest.raises(ValueError, match="more than max_boxes"):
        tr.attach_course(mujoco.MjSpec(), easy, "boxes", max_boxes=3)
    small_spec = mujoco.MjSpec()
    tr.attach_course(small_spec, flat, "boxes")
    with pytest.raises(ValueError, match="blocks, the model 1 boxes"):
        tr.update_boxes(small_spec.compile(), easy)


def test_flat_course_compiles_to_a_flat_hfield():
    course = tr.generate_course(tr.TerrainConfig(terrain="flat"), 0)
    model, data, _ = compiled(course, "hfield")
    pts = np.array([[0.0, 0.0], [3.3, -1.2], [5.9, 1.9]])
    assert ray_heights(model, data, pts) == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)


# ----- height scanner -----
def test_scan_patterns_have_the_documented_points():
    line = tr.HeightScanConfig(pattern="line").points()
    assert line.shape == (41, 2) and line[0, 0] == 0.0 and line[-1, 0] == pytest.approx(2.0)
    assert np.diff(line[:, 0]) == pytest.approx(np.full(40, 0.05)) and not line[:, 1].any()
    grid = tr.HeightScanConfig().points()
    assert grid.shape == (187, 2)
    g = grid.reshape(17, 11, 2)
    assert g[:, 0, 0] == pytest.approx(np.linspace(-0.2, 1.4, 17)) and g[0, :, 1] == pytest.approx(
        np.linspace(-0.5, 0.5, 11)
    )
    with pytest.raises(ValueError, match="unknown scan pattern"):
        tr.HeightScanConfig(pattern="cone")
    with pytest.raises(ValueError, match="delay_steps"):
        tr.HeightScanConfig(delay_steps=-1)


def test_scanner_matches_height_at_and_rotates_with_yaw():
    course = tr.generate_course(tr.TerrainConfig(terrain="gaps", difficulty=0.5), 0)
    gap = next(s for s in course.segments if s.kind == "gap")
    scanner = tr.HeightScanner(tr.HeightScanConfig(pattern="line"))
    base = np.array([gap.obstacle_x[0] - 1.0, 0.2, 1.0])
    scanner.reset(course, np.random.default_rng(0), base, 0.0)
    rng = np.random.default_rng(5)
    for yaw in rng.uniform(-math.pi, math.pi, 10):
        pts = scanner.world_points(base, yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        expect = base[:2] + scanner.points_body @ np.array([[c, s], [-s, c]])
        assert pts == pytest.approx(expect)
        assert scanner.scan(base, yaw) == pytest.approx(course.heights_at(pts) - base[2])
    ahead = scanner.scan(base, 0.0)
    # facing +x the line reaches over the gap 1 m ahead: depth below the base from about 1.0 m on
    deep = np.flatnonzero(ahead < -1.5)
    assert scanner.points_body[deep[0], 0] == pytest.approx(1.0, abs=CELL + 1e-9)
    assert ahead[deep].min() == pytest.approx(-tr.gap_depth_m(0.5) - 1.0)
    # facing +y (across the course) it sees only the flat platform; facing -x, the run-up behind
    assert scanner.scan(base, math.pi / 2) == pytest.approx(np.full(41, -1.0))
    assert scanner.scan(base, math.pi).max() == pytest.approx(-1.0)
    clipped = tr.HeightScanner(tr.HeightScanConfig(pattern="line", clip_m=1.2))
    clipped.reset(course, np.random.default_rng(0), base, 0.0)
    assert clipped.scan(base, 0.0).min() == pytest.approx(-1.2)


def test_scanner_noise_is_seeded_and_has_the_configured_spread():
    course = tr.generate_course(tr.TerrainConfig(terrain="boxes", difficulty=0.5), 0)
    base = np.array([1.0, 0.0, 1.0])
    truth = None
    outs = {}
    configs = {
        "point": tr.HeightScanConfig(noise_std_m=0.02),
        "offset": tr.HeightScanConfig(offset_std_m=0.05),
    }
    for name, cfg in configs.items():
        scanner = tr.HeightScanner(cfg)
        scanner.reset(course, np.random.default_rng(7), base, 0.0)
        truth = scanner.scan(base, 0.0)
        errs = np.array([scanner.observe(base, 0.0) - truth for _ in range(400)])
        outs[name] = errs
        again = tr.HeightScanner(cfg)
        again.reset(course, np.random.default_rng(7), base, 0.0)
        assert np.array_equal(again.observe(base, 0.0), errs[0] + truth)  # same generator, same noise
    point, offset = outs["point"], outs["offset"]
    assert point.std() == pytest.approx(0.02, rel=0.05) and abs(point.mean()) < 0.002
    assert point.std(axis=1).mean() == pytest.approx(0.02, rel=0.1)  # independent across points
    assert offset.std(axis=1).max() < 1e-9  # one offset for the whole scan
    assert offset[:, 0].std() == pytest.approx(0.05, rel=0.15)
    clean = tr.HeightScanner()
    clean.reset(course, np.random.default_rng(0), base, 0.0)
    assert np.array_equal(clean.observe(base, 0.0), truth)


def test_scanner_delay_returns_the_scan_of_k_steps_ago():
    course = tr.generate_course(tr.TerrainConfig(terrain="stairs", difficulty=1.0), 0)
    k = 3
    scanner = tr.HeightScanner(tr.HeightScanConfig(pattern="line", delay_steps=k))
    poses = [np.array([0.5 + 0.2 * t, 0.0, 1.0]) for t in range(12)]
    first = scanner.reset(course, np.random.default_rng(0), poses[0], 0.0)
    truths = [scanner.scan(p, 0.0) for p in poses]
    assert np.array_equal(first, truths[0])
    for t in range(1, len(poses)):
        out = scanner.observe(poses[t], 0.0)
        assert np.array_equal(out, truths[max(t - k, 0)])
        if t == 6:
            saved = scanner.get_state()
            expect_next = [truths[max(u - k, 0)] for u in range(7, 10)]
    assert len({truths[t].tobytes() for t in range(len(poses))}) > 3  # the scans do change along the way
    scanner.set_state(saved)
    for u, expect in zip(range(7, 10), expect_next, strict=True):
        assert np.array_equal(scanner.observe(poses[u], 0.0), expect)
    with pytest.raises(RuntimeError, match="reset"):
        tr.HeightScanner().observe(poses[0], 0.0)


# ----- composition with the humanoid -----
@pytest.mark.parametrize("mode", ["boxes", "hfield"])
def test_h1_2_stands_on_an_attached_course(mode):
    course = tr.generate_course(tr.TerrainConfig(terrain="mixed", difficulty=0.5), 0)
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    tr.attach_course(spec, course, mode)
    emb = EMBODIMENTS.get("h1_2")()
    emb.build(spec)
    model = spec.compile()
    data = mujoco.MjData(model)
    emb.bind(model)
    emb.reset(model, data, np.random.default_rng(0))
    terrain = set(tr.terrain_geom_ids(model).tolist())
    feet = {emb.foot_geom["left"], emb.foot_geom["right"]}
    for _ in range(25):  # half a second of held start pose
        emb.apply_action(model, data, emb.home_action)
        for _ in range(10):
            mujoco.mj_step(model, data)
    pairs = {(int(g1), int(g2)) for g1, g2 in zip(data.contact.geom1, data.contact.geom2, strict=True)}
    touching = {g for pair in pairs for g in pair if set(pair) & terrain}
    assert feet <= touching  # both soles on the start pad's terrain geom
    assert data.xpos[emb.pelvis_body][2] == pytest.approx(1.0, abs=0.1)
