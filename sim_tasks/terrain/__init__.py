"""Parkour terrain: seeded courses on a height grid, their MuJoCo geometry, and a grid height scan.

- ``course``: ``TerrainConfig`` -> ``generate_course(config, rng)`` -> ``Course`` (grid, blocks, segments,
  ``heights_at`` / ``is_hole`` / ``edge_distance``), with the product's difficulty formulas.
- ``geometry``: ``attach_course(spec, course, mode="hfield" | "boxes")``; ``update_hfield`` /
  ``update_boxes`` put a new course into a compiled model (a new episode, a new difficulty).
- ``scan``: ``HeightScanner`` (a pattern ahead of the robot read from the grid, with noise and delay).
"""

from sim_tasks.terrain.course import (
    DEFAULT_MIX,
    SEGMENT_TYPES,
    TERRAIN_TYPES,
    Block,
    Course,
    CourseLayout,
    Segment,
    TerrainConfig,
    box_height_m,
    gap_count,
    gap_depth_m,
    gap_width_m,
    generate_course,
    step_height_m,
    stone_gap_m,
    stone_size_m,
)
from sim_tasks.terrain.geometry import MODES, attach_course, terrain_geom_ids, update_boxes, update_hfield
from sim_tasks.terrain.scan import SCAN_PATTERNS, HeightScanConfig, HeightScanner

__all__ = [
    "DEFAULT_MIX",
    "MODES",
    "SCAN_PATTERNS",
    "SEGMENT_TYPES",
    "TERRAIN_TYPES",
    "Block",
    "Course",
    "CourseLayout",
    "HeightScanConfig",
    "HeightScanner",
    "Segment",
    "TerrainConfig",
    "attach_course",
    "box_height_m",
    "gap_count",
    "gap_depth_m",
    "gap_width_m",
    "generate_course",
    "step_height_m",
    "stone_gap_m",
    "stone_size_m",
    "terrain_geom_ids",
    "update_boxes",
    "update_hfield",
]
