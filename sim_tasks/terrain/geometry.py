"""A course as MuJoCo geometry: one height field, or one box per flat-topped block.

``attach_course(spec, course, mode)`` adds the terrain to an ``mujoco.MjSpec`` (a task's ``build()``), as
world geoms that touch robot geoms (contype 1, conaffinity 1, condim 3):

- ``mode="hfield"``: an hfield asset and a geom, both named ``terrain``. MuJoCo draws a height field over
  ``[-rx, rx] x [-ry, ry]`` about the geom's position, vertex ``(row r, column c)`` at
  ``x = -rx + 2 rx c / (ncol - 1)``, ``y = -ry + 2 ry r / (nrow - 1)``, at height
  ``pos_z + data[r, c] * elevation_z``, and closes it with a base down to ``pos_z - base_z``; the compiler
  rescales the data to [0, 1]. So the grid (rows along y) maps one to one: ``rx = (nx - 1) cell / 2``,
  the geom at the grid's centre and at z = the lowest height, ``elevation_z`` = the height range, data =
  (h - low) / range. ``z_range`` fixes (low, high) instead of the course's own, so that a later course of
  the same grid shape can be written into the compiled model by ``update_hfield`` (a curriculum changes the
  difficulty without recompiling; the geom's bounding box, which the collision broad phase reads, comes
  from the compiled size and so already covers the whole range). Because the compiler rescales the data
  to their own [min, max], a course that does not span ``z_range`` compiles wrongly scaled: call
  ``update_hfield(model, course)`` after compiling (a task's ``bind()``), as for every later course.
- ``mode="boxes"``: one box per block of ``course.blocks`` (gaps, stones, boxes and stairs are piecewise
  flat), each from its top down to ``base_m`` below the course's lowest block: exact vertical edges instead
  of the height field's one-cell slopes. Each box is the only geom of its own static body (both named
  ``terrain_box_<i>``, welded to the world, so boxes never collide with each other), with an explicit unit
  inertia at the body origin: then moving and resizing a box at run time is a matter of ``body_pos``,
  ``geom_size`` and the three bounding volumes the collision pipeline reads (``geom_rbound``,
  ``geom_aabb``, the body's one-node ``bvh_aabb``), which ``update_boxes`` writes. ``max_boxes`` compiles a
  pool larger than this course needs (``TerrainConfig.max_blocks()`` of the hardest config); the spare
  boxes are parked far below the course.

Measured (``scripts/bench_terrain.py``; README "Parkour terrain"): the boxes keep the exact edges (objects
placed over an edge stay or fall as the geometry says), rest without jitter and step about as fast as a
plane, while a height field with 0.05 m cells puts up to 50 contacts under a foot and steps several times
slower; parkour courses use ``boxes`` and keep the height field for terrain that is not piecewise flat.
"""

from __future__ import annotations

import mujoco
import numpy as np

from sim_tasks.terrain.course import Course

MODES = ("hfield", "boxes")
DEFAULT_RGBA = (0.45, 0.47, 0.5, 1.0)
#: where spare boxes of a pool wait (m), and their half size
PARK_POS = (0.0, 0.0, -1000.0)
PARK_HALF = (0.01, 0.01, 0.01)


def _box_pose(course: Course, i: int, base_m: float) -> tuple[list[float], list[float]]:
    """Centre and half size of the box of block ``i`` (down to ``base_m`` below the lowest block)."""
    bottom = min(b.top_z for b in course.blocks) - base_m
    b = course.blocks[i]
    half = [(b.x1 - b.x0) / 2, (b.y1 - b.y0) / 2, (b.top_z - bottom) / 2]
    return [(b.x0 + b.x1) / 2, (b.y0 + b.y1) / 2, (b.top_z + bottom) / 2], half


def _normalized(course: Course, low: float, high: float) -> np.ndarray:
    span = high - low
    if span <= 0:
        return np.zeros(course.heights.shape)
    return (course.heights - low) / span


def attach_course(
    spec: mujoco.MjSpec,
    course: Course,
    mode: str = "hfield",
    *,
    name: str = "terrain",
    base_m: float = 0.5,
    z_range: tuple[float, float] | None = None,
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001),
    rgba: tuple[float, float, float, float] = DEFAULT_RGBA,
    material: str | None = None,
    max_boxes: int | None = None,
) -> list[str]:
    """Add ``course`` to ``spec``'s world body; returns the names of the geoms added.

    ``base_m``: thickness of the solid below the lowest height. ``z_range`` (hfield only): the (low, high)
    heights the height field spans (default: the course's own; see ``TerrainConfig.height_bounds_m``).
    ``max_boxes`` (boxes only): boxes to compile (default: as many as the course has blocks).
    """
    if mode not in MODES:
        raise ValueError(f"unknown terrain mode {mode!r} (known: {', '.join(MODES)})")
    if base_m <= 0:
        raise ValueError(f"base_m must be positive, got {base_m}")
    h_low, h_high = float(course.heights.min()), float(course.heights.max())
    common = {"contype": 1, "conaffinity": 1, "condim": 3, "friction": list(friction), "rgba": list(rgba)}
    if material is not None:
        common["material"] = material
    if mode == "hfield":
        low, high = z_range if z_range is not None else (h_low, h_high)
        if h_low < low - 1e-9 or h_high > high + 1e-9:
            raise ValueError(f"course heights [{h_low:.3f}, {h_high:.3f}] m fall outside z_range {z_range}")
        ny, nx = course.shape
        rx, ry = (nx - 1) * course.cell_m / 2, (ny - 1) * course.cell_m / 2
        # A flat course still needs a positive elevation; its data are all 0, so the value is immaterial.
        elevation = high - low if high > low else 1.0
        spec.add_hfield(name=name, nrow=ny, ncol=nx, size=[rx, ry, elevation, base_m],
                        userdata=_normalized(course, low, high).ravel().tolist())
        spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=name,
                                pos=[course.origin[0] + rx, course.origin[1] + ry, low], **common)
        return [name]
    n = len(course.blocks) if max_boxes is None else max_boxes
    if n < len(course.blocks):
        raise ValueError(f"the course has {len(course.blocks)} blocks, more than max_boxes {max_boxes}")
    names = []
    for i in range(n):
        spare = i >= len(course.blocks)
        pos, half = (list(PARK_POS), list(PARK_HALF)) if spare else _box_pose(course, i, base_m)
        box_name = f"{name}_box_{i}"
        body = spec.worldbody.add_body(name=box_name, pos=pos)
        # An explicit inertia keeps the body's inertial frame at its origin, axis-aligned: the frame of the
        # body's bounding volume, which update_boxes rewrites (an inferred one may turn a square box's frame).
        body.explicitinertial = True
        body.mass = 1.0
        body.inertia = [1.0, 1.0, 1.0]
        body.ipos = [0.0, 0.0, 0.0]
        body.iquat = [1.0, 0.0, 0.0, 0.0]
        body.add_geom(name=box_name, type=mujoco.mjtGeom.mjGEOM_BOX, size=half, **common)
        names.append(box_name)
    return names


def update_boxes(model: mujoco.MjModel, course: Course, name: str = "terrain", base_m: float = 0.5) -> None:
    """Move and resize a compiled pool of terrain boxes to ``course``'s blocks; park the spare ones.

    The model must come from ``attach_course(..., mode="boxes")`` with at least as many boxes as the course
    has blocks (``max_boxes``). Call ``mujoco.mj_forward`` (or step) before reading positions; a renderer
    needs nothing more.
    """
    bodies = []
    i = 0
    while True:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{name}_box_{i}")
        if bid < 0:
            break
        bodies.append(bid)
        i += 1
    if len(bodies) < len(course.blocks):
        raise ValueError(f"the course has {len(course.blocks)} blocks, the model {len(bodies)} boxes")
    for i, bid in enumerate(bodies):
        pos, half = _box_pose(course, i, base_m) if i < len(course.blocks) else (PARK_POS, PARK_HALF)
        gid = int(model.body_geomadr[bid])
        if model.body_geomnum[bid] != 1 or model.body_bvhnum[bid] != 1:
            raise ValueError(f"body {name}_box_{i} is not a one-box terrain body")
        model.body_pos[bid] = pos
        model.geom_size[gid] = half
        model.geom_rbound[gid] = float(np.linalg.norm(half))
        model.geom_aabb[gid] = [0.0, 0.0, 0.0, *half]
        model.bvh_aabb[model.body_bvhadr[bid]] = [0.0, 0.0, 0.0, *half]


def update_hfield(model: mujoco.MjModel, course: Course, name: str = "terrain") -> None:
    """Write ``course``'s heights into a compiled model's height field ``name`` (same grid, same z range).

    The new course must have the compiled grid's shape, cell and origin (courses of one config with
    ``grid_length_m`` set do) and heights inside the range the field was compiled with. A renderer that
    already uploaded the field needs ``mujoco.mjr_uploadHField`` afterwards.
    """
    hid = model.hfield(name).id
    nrow, ncol = int(model.hfield_nrow[hid]), int(model.hfield_ncol[hid])
    if (nrow, ncol) != course.shape:
        raise ValueError(f"course grid {course.shape} differs from the compiled height field's {nrow, ncol}")
    gid = model.geom(name).id
    rx, ry, elevation, _ = model.hfield_size[hid]
    half = ((ncol - 1) * course.cell_m / 2, (nrow - 1) * course.cell_m / 2)
    centre = (course.origin[0] + half[0], course.origin[1] + half[1])
    same_place = np.allclose(model.geom_pos[gid, :2], centre, atol=1e-6)
    if not (same_place and np.allclose((rx, ry), half, atol=1e-6)):
        raise ValueError("course origin or cell differs from the compiled height field's")
    low = float(model.geom_pos[gid, 2])
    high = low + float(elevation)
    if course.heights.min() < low - 1e-6 or course.heights.max() > high + 1e-6:
        raise ValueError(
            f"course heights [{course.heights.min():.3f}, {course.heights.max():.3f}] m fall outside the "
            f"compiled height field's [{low:.3f}, {high:.3f}] m"
        )
    adr = int(model.hfield_adr[hid])
    model.hfield_data[adr : adr + nrow * ncol] = _normalized(course, low, high).ravel()


def terrain_geom_ids(model: mujoco.MjModel, name: str = "terrain") -> np.ndarray:
    """Ids of the geoms ``attach_course`` added under ``name`` (either mode), e.g. to classify contacts."""
    prefix = f"{name}_box_"
    ids = [i for i in range(model.ngeom) if (n := model.geom(i).name) == name or n.startswith(prefix)]
    return np.array(ids, dtype=int)
