"""Humanoid parkour: cross a generated obstacle course (gaps, stepping stones, boxes, stairs) to its end.

Gymnasium id ``sim_tasks/Parkour-v0``; the ``humanoid`` embodiment family (``h1_2``); control at 50 Hz on a
2 ms physics step. The scene (``assets/parkour.xml``) has no floor: the course (``sim_tasks.terrain``) is the
only ground, one MuJoCo box per flat-topped block, so gaps and pits are real holes. The model is compiled
once with a pool of boxes for the hardest course of the config (difficulty 1); every episode draws a new
course seed from the env's generator and moves the boxes (``update_boxes``), so ``set_difficulty`` (a
curriculum) changes the course without recompiling.

Options (config fields, also ``bimanual-record`` flags): ``terrain`` (gaps | stones | boxes | stairs | flat
| mixed), ``difficulty`` in [0, 1] and the course knobs of ``TerrainConfig`` (``segments``, ``platform_m``,
``start_pad_m``, ``end_pad_m``, ``width_m``, ``stones_per_segment``, ``box_length_m``, ``stairs_steps``,
``stairs_landing_m``, ``tread_m``, ``flat_length_m``, ``mix``); the height scan (``scan_*``), the
privileged copy of the scan (``privileged_scan``) and the head depth camera (``depth_camera``,
``depth_size``, ``depth_max_m``). A bad terrain type, a difficulty outside [0, 1] or a course that cannot be
generated is a one-line ValueError.

Observation (``environment_state``), in this order:

| values | what |
|---|---|
| 61 | the locomotion observation of ``walk`` (``sim_tasks.tasks.locomotion``): base angular velocity, |
|    | projected gravity, command (vx, vy, yaw rate), leg joint positions / velocities / previous actions, |
|    | arm joint positions and velocities x 0.05, wrist forces x 0.1 |
| 3  | base linear velocity (m/s, pelvis frame) |
| N  | height scan: terrain height minus the pelvis z (m) at the scan pattern ahead of the robot, read from |
|    | the course grid (``HeightScanner``; default 17 x 11 points, 0.2 m behind to 1.4 m ahead, +-0.5 m to |
|    | the sides, x-major), with the student's noise (``scan_noise_std_m``, ``scan_offset_std_m``) and delay |
|    | (``scan_delay_steps``) |
| N  | ``privileged_scan=True`` only: the same scan without noise or delay (the teacher's, for distillation) |
| HW | ``depth_camera=True`` only: the ``head`` camera's depth image (``depth_size`` squared, metres, |
|    | clipped to ``depth_max_m``, row-major from the top left), rendered only when this option is on |

The true scan is also ``task.true_scan(data)`` and the depth image ``task.depth_image(data)`` (H, W).

Command: (vx, 0, 0), vx drawn from ``vx_range`` per episode: the course runs along +x.

Randomization: the command, a push of up to ``push_mps`` at the start (as ``walk``), the course seed (the
segment order of a mixed course, the run-up lengths, the stones' lateral offsets) and the scan noise.

Reward (terms as a dict, summed; the scales are ``reward_<term>`` config fields):

| term | when | value |
|---|---|---|
| ``approach`` | a foot on the terrain | min(v_x, c_x) / c_x (forward speed towards the course end) |
| ``takeoff`` | the tick both feet leave the terrain | clip(v_com,z, 0, 1) m/s |
| ``flight`` | both feet off the terrain | min(1, clearance / ``clearance_target_m``) |
| ``clearance`` | a foot off the terrain over an obstacle | max(0, ``clearance_target_m`` - its clearance) m |
| ``landing_impact`` | a foot touches down | (downward sole speed at touchdown)^2 |
| ``foothold`` | a foot touches down | share of 9 sole points (centre, corners, edges) over lower terrain |
| ``recovery`` | ``recovery_window_s`` after an obstacle landing, until stable | abs(pelvis ang. vel.)^2 |
| ``base_height`` | always | (pelvis z - the lower sole z - 0.96)^2 |
| ``upright`` | always | abs(projected gravity xy)^2 |
| ``action_rate`` | always | abs(joint targets - previous joint targets)^2 |
| ``torque`` | always | abs(actuator torques)^2 |
| ``success`` | the tick the course end is reached | 1 |
| ``termination`` | fallen | 1 |

A foot in the air is *over an obstacle* while its sole (centre, corners and edge midpoints) is not wholly over
one top: it straddles an edge, or it is over a gap or a pit; its *clearance* is then the sole's height above
the highest top under those points. Both read the course's blocks (exact edges; the grid's bilinear
heights slope each edge over a cell). An *obstacle landing* is the touchdown of a foot that was over an
obstacle in the air, or the end of a flight phase; it is *stable* once abs(pelvis angular velocity) <
``stable_gyro_rad_s`` and abs(v_com,z) < ``stable_com_vz_mps``.

Falls: the pelvis less than ``fall_height_m`` above the lower sole, tilted more than ``fall_tilt_rad``, or a
sole below ``hole_fall_m`` (down a gap or a pit) ends the episode and is reported as ``fallen``.

Metrics (``evaluate``): ``success`` (both feet wholly on the end pad, never fallen; stays True), ``fallen``,
``fell_into_hole``, ``distance_m`` (farthest pelvis x reached), ``progress`` (that over the course end's x),
``clearance_m`` (lowest clearance of a foot over an obstacle; 0 when none was crossed),
``obstacle_crossings``, ``landings`` (obstacle landings), ``landing_impact_bw`` (peak ground force on the
feet within ``impact_window_s`` of an obstacle landing, in body weights), ``touchdown_speed_mps`` (peak
downward sole speed at an obstacle landing), ``time_to_stable_s`` (mean over obstacle landings;
``recovery_window_s`` for one that never settles), ``course_seed``, ``difficulty``, ``course_end_m``.

Version history: v0 — first release.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from sim_tasks.checks import positive, within
from sim_tasks.embodiments.base import Embodiment
from sim_tasks.geometry import tilt_of
from sim_tasks.rendering import CameraRenderer
from sim_tasks.tasks.contacts import geom_lut
from sim_tasks.tasks.locomotion import NOMINAL_HEIGHT_M, WalkConfig, WalkTask
from sim_tasks.terrain import (
    SCAN_PATTERNS,
    TERRAIN_TYPES,
    CourseLayout,
    HeightScanConfig,
    HeightScanner,
    TerrainConfig,
    attach_course,
    generate_course,
    terrain_geom_ids,
    update_boxes,
)

#: sole half-extents (x, y) of the humanoid family's feet (h1_2), for footprints
FOOT_HALF_M = (0.11, 0.05)
#: the TerrainConfig fields a parkour config carries under the same names
TERRAIN_FIELDS = tuple(f.name for f in dataclasses.fields(CourseLayout))
_FOOT = {"left": 1, "right": 2}
_TERRAIN = 4


@dataclass(frozen=True)
class ParkourConfig(WalkConfig, CourseLayout):
    """Course (the ``CourseLayout`` knobs of ``TerrainConfig``), height scan, depth camera, reward scales and
    thresholds (SI)."""

    #: 150 s: the default mixed course (8 segments, 30-33 m) takes the teacher ~105 s at ~0.3 m/s; at 3000
    #: steps (60 s) it timed out at ~57% of the course in 20 of 20 episodes without a fall (d = 0)
    episode_steps: int = 7500
    terminate_on_success: bool = True
    vx_range: tuple[float, float] = (0.4, 0.4)
    vy_range: tuple[float, float] = (0.0, 0.0)
    yaw_rate_range: tuple[float, float] = (0.0, 0.0)
    command_change: bool = False
    # --- the course (sim_tasks.terrain.CourseLayout's fields; a mixed course by default)
    terrain: str = "mixed"
    difficulty: float = 0.1
    # --- height scan (sim_tasks.terrain.HeightScanConfig)
    scan_pattern: str = "grid"
    scan_grid_shape: tuple[int, int] = (17, 11)
    scan_grid_x_m: tuple[float, float] = (-0.2, 1.4)
    scan_grid_y_m: tuple[float, float] = (-0.5, 0.5)
    scan_noise_std_m: float = 0.0
    scan_offset_std_m: float = 0.0
    scan_delay_steps: int = 0
    scan_clip_m: float | None = None
    #: append the noise- and delay-free scan to the observation (teacher / distillation data)
    privileged_scan: bool = False
    # --- head depth camera (rendered only when on)
    depth_camera: bool = False
    depth_size: int = within(8, 256, default=64)
    depth_max_m: float = positive(3.0)
    # --- falls, phases and metric thresholds
    #: a sole below this height (m) has gone down a gap or a pit
    hole_fall_m: float = -0.2
    clearance_target_m: float = positive(0.05)
    recovery_window_s: float = positive(1.0)
    impact_window_s: float = positive(0.15)
    stable_gyro_rad_s: float = positive(0.6)
    stable_com_vz_mps: float = positive(0.15)
    # --- reward scales (the module docstring gives each term)
    reward_approach: float = 1.0
    reward_takeoff: float = 0.5
    reward_flight: float = 0.5
    reward_clearance: float = -10.0
    reward_landing_impact: float = -0.5
    reward_foothold: float = -1.0
    reward_recovery: float = -0.05
    reward_success: float = 50.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.arm_task != "idle":
            raise ValueError(f"parkour supports arm_task 'idle' only, got {self.arm_task!r}")
        if self.terrain not in TERRAIN_TYPES:
            raise ValueError(f"unknown terrain type {self.terrain!r} (known: {', '.join(TERRAIN_TYPES)})")
        if self.vx_range[0] <= 0:
            raise ValueError(f"vx_range must be positive (the course runs along +x), got {self.vx_range}")
        self.terrain_config()  # an ungeneratable course raises here, with TerrainConfig's message
        self.terrain_config(difficulty=1.0)  # the compiled pool must hold the hardest course too
        if self.scan_pattern not in SCAN_PATTERNS:
            raise ValueError(
                f"unknown scan pattern {self.scan_pattern!r} (known: {', '.join(SCAN_PATTERNS)})"
            )
        self.scan_config()
        if self.hole_fall_m >= 0:
            raise ValueError(f"hole_fall_m must be below the ground (< 0), got {self.hole_fall_m}")

    def terrain_config(self, **overrides: Any) -> TerrainConfig:
        """The course's ``TerrainConfig`` (ValueError, one line, for a course that cannot be generated)."""
        values = {name: getattr(self, name) for name in TERRAIN_FIELDS}
        values.update(overrides)
        values["platform_m"] = tuple(values["platform_m"])
        values["mix"] = tuple(values["mix"])
        return TerrainConfig(**values)

    def scan_config(self) -> HeightScanConfig:
        return HeightScanConfig(
            pattern=self.scan_pattern,
            grid_shape=tuple(self.scan_grid_shape),
            grid_x_m=tuple(self.scan_grid_x_m),
            grid_y_m=tuple(self.scan_grid_y_m),
            noise_std_m=self.scan_noise_std_m,
            offset_std_m=self.scan_offset_std_m,
            delay_steps=self.scan_delay_steps,
            clip_m=self.scan_clip_m,
        )


class ParkourTask(WalkTask[ParkourConfig]):
    """Cross the course to its end pad without falling (see the module docstring for the spec)."""

    name = "parkour"
    version = 0
    description = "Cross the obstacle course ahead (gaps, stepping stones, boxes, stairs) and reach its end."
    scene_file = "parkour.xml"

    #: the camera the depth option renders (the humanoid family's head camera)
    depth_camera_name = "head"

    def __init__(self, config: ParkourConfig | None = None, **overrides: Any) -> None:
        super().__init__(config, **overrides)
        self._terrain = self.config.terrain_config()
        self.scanner = HeightScanner(self.config.scan_config())

    # ----- scene -----
    def build(self, spec: mujoco.MjSpec) -> None:
        # a course of the hardest difficulty has the most blocks: the pool every later course fits in
        course = generate_course(self._terrain, 0)
        pool = self.config.terrain_config(difficulty=1.0).max_blocks()
        attach_course(spec, course, "boxes", max_boxes=max(pool, len(course.blocks)), material="terrain")

    def bind(self, model: mujoco.MjModel, embodiment: Embodiment) -> None:
        super().bind(model, embodiment)
        emb = self.emb
        self._terrain_geoms = terrain_geom_ids(model)
        foot_geoms = {s: model.geom(f"{s}_foot").id for s in emb.sides}
        self._lut = geom_lut(
            model, {**{_FOOT[s]: g for s, g in foot_geoms.items()}, _TERRAIN: self._terrain_geoms}
        )
        self._sole_sites = {s: model.site(f"{s}_sole").id for s in emb.sides}
        self._weight = float(model.body_subtreemass[emb.base_body]) * float(-model.opt.gravity[2])
        hx, hy = FOOT_HALF_M
        # the sole's centre, corners and edge midpoints
        self._footprint = np.array(
            [
                [0.0, 0.0],
                [hx, hy],
                [hx, -hy],
                [-hx, hy],
                [-hx, -hy],
                [hx, 0.0],
                [-hx, 0.0],
                [0.0, hy],
                [0.0, -hy],
            ]
        )
        self._depth: CameraRenderer | None = None
        self._force = np.zeros(6)
        self._load_course(0)
        self._reset_parkour_state()

    # ----- the course -----
    @property
    def terrain(self) -> TerrainConfig:
        """The course config of the next episodes (``set_difficulty`` changes its difficulty)."""
        return self._terrain

    def set_difficulty(self, difficulty: float) -> None:
        """Generate the next episodes' courses at ``difficulty`` (a curriculum; the model stays compiled)."""
        self._terrain = dataclasses.replace(self._terrain, difficulty=float(difficulty))

    def _load_course(self, seed: int) -> None:
        self.course = generate_course(self._terrain, seed)
        self._course_seed = int(seed)
        update_boxes(self.model, self.course)
        b = self.course.blocks
        self._block_arrays = tuple(
            np.array([getattr(k, a) for k in b]) for a in ("x0", "x1", "y0", "y1", "top_z")
        )
        self._block_arrays += (np.array([k.is_hole for k in b]),)

    # ----- episode -----
    def _reset_parkour_state(self) -> None:
        sides = self.emb.sides
        self._contact = {s: True for s in sides}
        self._airborne = False
        self._sole_z = {s: 0.0 for s in sides}
        self._sole_vz = {s: 0.0 for s in sides}
        self._crossing = {s: False for s in sides}
        self._events: dict[str, Any] = {"touchdown": [], "takeoff": False, "success_now": False}
        self._clear_now: dict[str, float] = {}
        self._max_x = 0.0
        self._min_clearance = math.inf
        self._crossings = 0
        self._landings = 0
        self._landing_t: float | None = None
        self._stable_times: list[float] = []
        self._peak_force = 0.0
        self._peak_touchdown = 0.0
        self._reached = False
        self._hole_fall = False
        self._scan_obs = np.zeros(self.scanner.size)
        self._scan_rng = np.random.default_rng(0)

    def initialize_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator
    ) -> None:
        super().initialize_episode(model, data, rng)
        self._load_course(int(rng.integers(2**31 - 1)))
        self._reset_parkour_state()
        # the scan noise has its own generator, so that its state can be saved with the env's state
        self._scan_rng = np.random.default_rng(int(rng.integers(2**63 - 1)))
        mujoco.mj_kinematics(model, data)
        pos, _ = self.emb.base_pose(data)
        self._scan_obs = self.scanner.reset(self.course, self._scan_rng, pos, self._yaw(data))
        for s in self.emb.sides:
            self._sole_z[s] = float(data.site_xpos[self._sole_sites[s]][2])
        self._max_x = float(pos[0])

    def _yaw(self, data: mujoco.MjData) -> float:
        mat = data.xmat[self.emb.base_body]
        return math.atan2(mat[3], mat[0])

    # ----- per-step bookkeeping -----
    def foot_contacts(self, data: mujoco.MjData) -> dict[str, bool]:
        """Per side, whether its foot touches the terrain now."""
        n = data.ncon
        c1, c2 = self._lut[data.contact.geom1[:n]], self._lut[data.contact.geom2[:n]]
        terrain = ((c1 & _TERRAIN) != 0) | ((c2 & _TERRAIN) != 0)
        return {s: bool(np.any(terrain & (((c1 | c2) & f) != 0))) for s, f in _FOOT.items()}

    def foot_force(self, model: mujoco.MjModel, data: mujoco.MjData) -> float:
        """Total normal force (N) between the feet and the terrain."""
        n = data.ncon
        c1, c2 = self._lut[data.contact.geom1[:n]], self._lut[data.contact.geom2[:n]]
        codes = c1 | c2
        idx = np.flatnonzero(((codes & _TERRAIN) != 0) & ((codes & 3) != 0))
        total = 0.0
        for i in idx:
            mujoco.mj_contactForce(model, data, int(i), self._force)
            total += float(self._force[0])
        return total

    def _footprint_points(self, data: mujoco.MjData, side: str) -> np.ndarray:
        """World xy of the sole's centre, corners and edge midpoints (9, 2)."""
        sid = self._sole_sites[side]
        mat = data.site_xmat[sid]
        c, s = mat[0], mat[3]
        norm = math.hypot(c, s) or 1.0
        c, s = c / norm, s / norm
        fp = self._footprint
        pts = np.empty_like(fp)
        pts[:, 0] = data.site_xpos[sid][0] + c * fp[:, 0] - s * fp[:, 1]
        pts[:, 1] = data.site_xpos[sid][1] + s * fp[:, 0] + c * fp[:, 1]
        return pts

    def under_foot(self, data: mujoco.MjData, side: str) -> tuple[float, bool]:
        """(highest top under the sole, whether the sole straddles an edge or is over a hole).

        From the course's blocks (exact edges; the grid's bilinear heights slope each edge over a cell, which
        would read a foot that just lifted off beside a riser as below the terrain), at the sole's centre,
        corners and edge midpoints: a sole straddles an edge when they are not all on one top.
        """
        tops, holes = self._point_tops(self._footprint_points(data, side))
        top = float(tops.max())
        return top, bool(holes.any() or top - float(tops.min()) > 0.01)

    def _point_tops(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact surface height at points (N, 2), the highest block holding each (-inf off the course), and
        whether that block is a hole (off the course counts as one)."""
        bx0, bx1, by0, by1, bz, hole = self._block_arrays
        x, y = pts[:, 0][None, :], pts[:, 1][None, :]
        held = (bx0[:, None] <= x) & (x <= bx1[:, None]) & (by0[:, None] <= y) & (y <= by1[:, None])
        z = np.where(held, bz[:, None], -np.inf)
        best = z.argmax(axis=0)
        tops = z[best, np.arange(len(pts))]
        return tops, hole[best] | ~np.isfinite(tops)

    def after_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        # the walk task's bookkeeping without its velocity-tracking windows (parkour reports none)
        self.count_step(data)
        c = self.config
        t = float(data.time)
        contacts = self.foot_contacts(data)
        touchdown: list[str] = []
        clear: dict[str, float] = {}
        for s in self.emb.sides:
            z = float(data.site_xpos[self._sole_sites[s]][2])
            self._sole_vz[s] = (z - self._sole_z[s]) / self.dt
            self._sole_z[s] = z
            if contacts[s] and not self._contact[s]:
                touchdown.append(s)
            elif not contacts[s] and (under := self.under_foot(data, s))[1]:
                clearance = z - under[0]
                clear[s] = clearance
                if not self._crossing[s]:
                    self._crossings += 1
                self._crossing[s] = True
                self._min_clearance = min(self._min_clearance, clearance)
        airborne = not any(contacts.values())
        takeoff = airborne and not self._airborne
        # obstacle landings: a foot that crossed an obstacle touches down, or a flight ends
        landed = any(self._crossing[s] for s in touchdown) or (self._airborne and not airborne)
        if landed:
            self._close_landing(t)
            self._landings += 1
            self._landing_t = t
            # a flight ends with a touchdown too, so ``touchdown`` is never empty here
            self._peak_touchdown = max(self._peak_touchdown, *(-self._sole_vz[s] for s in touchdown))
        for s in touchdown:
            self._crossing[s] = False
        if self._landing_t is not None:
            since = t - self._landing_t
            if since <= c.impact_window_s:
                self._peak_force = max(self._peak_force, self.foot_force(model, data) / self._weight)
            if self.stable(data):
                self._stable_times.append(since)
                self._landing_t = None
            elif since >= c.recovery_window_s:
                self._close_landing(t)
        self._contact, self._airborne = contacts, airborne
        self._clear_now = clear
        pos, _ = self.emb.base_pose(data)
        self._max_x = max(self._max_x, float(pos[0]))
        if data.site_xpos[self._sole_sites["left"]][2] < c.hole_fall_m or (
            data.site_xpos[self._sole_sites["right"]][2] < c.hole_fall_m
        ):
            self._hole_fall = True
        reached = self.at_course_end(data) and not self._fallen
        self._events = {
            "touchdown": touchdown,
            "takeoff": takeoff,
            "success_now": reached and not self._reached,
        }
        self._reached = self._reached or reached
        self._scan_obs = self.scanner.observe(pos, self._yaw(data))

    def _close_landing(self, t: float) -> None:
        """An open landing that never settled counts the whole recovery window."""
        if self._landing_t is not None:
            self._stable_times.append(min(t - self._landing_t, self.config.recovery_window_s))
            self._landing_t = None

    def stable(self, data: mujoco.MjData) -> bool:
        c = self.config
        gyro = self.emb.sensor(data, "imu_gyro")
        vz = float(self.emb.sensor(data, "com_vel")[2])
        return bool(np.linalg.norm(gyro) < c.stable_gyro_rad_s and abs(vz) < c.stable_com_vz_mps)

    def at_course_end(self, data: mujoco.MjData) -> bool:
        """Both soles wholly past the start of the end pad."""
        end = self.course.end_x + FOOT_HALF_M[0]
        return all(data.site_xpos[self._sole_sites[s]][0] > end for s in self.emb.sides)

    def support_gap(self, data: mujoco.MjData) -> float:
        """Pelvis height above the lower sole (m)."""
        low = min(float(data.site_xpos[self._sole_sites[s]][2]) for s in self.emb.sides)
        return float(data.xpos[self.emb.base_body][2]) - low

    def is_fallen(self, data: mujoco.MjData) -> bool:
        c = self.config
        tilt = tilt_of(data.xmat[self.emb.base_body].reshape(3, 3))
        low = min(float(data.site_xpos[self._sole_sites[s]][2]) for s in self.emb.sides)
        return bool(self.support_gap(data) < c.fall_height_m or tilt > c.fall_tilt_rad or low < c.hole_fall_m)

    # ----- observations -----
    def extra_state_names(self) -> list[str]:
        c = self.config
        n = len(c.scan_config().points())
        names = [f"base_lin_vel_{a}" for a in "xyz"] + [f"scan_{i}" for i in range(n)]
        if c.privileged_scan:
            names += [f"scan_truth_{i}" for i in range(n)]
        if c.depth_camera:
            names += [f"depth_{r}_{q}" for r in range(c.depth_size) for q in range(c.depth_size)]
        return names

    def true_scan(self, data: mujoco.MjData) -> np.ndarray:
        """The privileged height scan: no noise, no delay (terrain height minus the pelvis z, m)."""
        return self.scanner.scan(data.xpos[self.emb.base_body], self._yaw(data))

    def depth_image(self, data: mujoco.MjData) -> np.ndarray:
        """The head camera's depth image (depth_size x depth_size, m, clipped to depth_max_m)."""
        if self._depth is None:
            size = self.config.depth_size
            self._depth = CameraRenderer(self.model, size, size, depth=True)
        return np.minimum(self._depth.render(data, self.depth_camera_name), self.config.depth_max_m)

    def extra_state(self, data: mujoco.MjData) -> np.ndarray:
        mat = data.xmat[self.emb.base_body].reshape(3, 3)
        v = data.qvel[self.emb.base_dofadr : self.emb.base_dofadr + 3]
        parts = [mat.T @ v, self._scan_obs]
        if self.config.privileged_scan:
            parts.append(self.true_scan(data))
        if self.config.depth_camera:
            parts.append(self.depth_image(data).ravel())
        return np.concatenate(parts)

    # ----- reward, metrics -----
    def reward_terms(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        c = self.config
        b = self.base_state(data)
        cmd_vx = float(self.command(data)[0])
        on_ground = any(self._contact.values())
        ev = self._events
        com_vz = float(self.emb.sensor(data, "com_vel")[2])
        target = c.clearance_target_m
        flight = 0.0
        if self._airborne:
            lowest = min(self._sole_z[s] - self.under_foot(data, s)[0] for s in self.emb.sides)
            flight = min(1.0, lowest / target)
        impact = sum(max(0.0, -self._sole_vz[s]) ** 2 for s in ev["touchdown"])
        foothold = sum(self._foothold_miss(data, s) for s in ev["touchdown"])
        recovering = self._landing_t is not None
        gyro = self.emb.sensor(data, "imu_gyro")
        # after_step has judged this state (at reset nothing has fallen yet)
        fallen = self._fallen
        return {
            "approach": c.reward_approach
            * (min(float(b["vel_heading"][0]), cmd_vx) / cmd_vx if on_ground else 0.0),
            "takeoff": c.reward_takeoff * (float(np.clip(com_vz, 0.0, 1.0)) if ev["takeoff"] else 0.0),
            "flight": c.reward_flight * flight,
            "clearance": c.reward_clearance * sum(max(0.0, target - v) for v in self._clear_now.values()),
            "landing_impact": c.reward_landing_impact * impact,
            "foothold": c.reward_foothold * foothold,
            "recovery": c.reward_recovery * (float(np.sum(gyro**2)) if recovering else 0.0),
            "base_height": c.reward_base_height * (self.support_gap(data) - NOMINAL_HEIGHT_M) ** 2,
            "upright": c.reward_upright * float(np.sum(b["gravity"][:2] ** 2)),
            "action_rate": c.reward_action_rate * float(np.sum((self._cur_ctrl - self._prev_ctrl) ** 2)),
            "torque": c.reward_torque * float(np.sum(data.actuator_force[self._joint_act] ** 2)),
            "success": c.reward_success if ev["success_now"] else 0.0,
            "termination": c.reward_termination if fallen else 0.0,
        }

    def _foothold_miss(self, data: mujoco.MjData, side: str) -> float:
        """Share of the sole's 9 points more than 3 cm above the terrain under them (an edge, a hole)."""
        heights, _ = self._point_tops(self._footprint_points(data, side))
        return float(np.mean(heights < self._sole_z[side] - 0.03))

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        end = float(self.course.end_x)
        return {
            "success": bool(self._reached and not self._fallen),
            "fallen": bool(self._fallen),
            "fell_into_hole": bool(self._hole_fall),
            "distance_m": self._max_x,
            "progress": float(np.clip(self._max_x / end, 0.0, 1.0)) if end > 0 else 1.0,
            "clearance_m": 0.0 if math.isinf(self._min_clearance) else float(self._min_clearance),
            "obstacle_crossings": int(self._crossings),
            "landings": int(self._landings),
            "landing_impact_bw": float(self._peak_force),
            "touchdown_speed_mps": float(self._peak_touchdown),
            "time_to_stable_s": float(np.mean(self._stable_times)) if self._stable_times else 0.0,
            "course_seed": int(self._course_seed),
            "difficulty": float(self._terrain.difficulty),
            "course_end_m": end,
        }

    # ----- state save / restore -----
    def get_state(self) -> dict[str, Any]:
        state = super().get_state()
        state["parkour"] = {
            "course_seed": self._course_seed,
            "difficulty": self._terrain.difficulty,
            "contact": dict(self._contact),
            "airborne": self._airborne,
            "sole_z": dict(self._sole_z),
            "sole_vz": dict(self._sole_vz),
            "crossing": dict(self._crossing),
            "events": {**self._events, "touchdown": list(self._events["touchdown"])},
            "clear_now": dict(self._clear_now),
            "max_x": self._max_x,
            "min_clearance": self._min_clearance,
            "crossings": self._crossings,
            "landings": self._landings,
            "landing_t": self._landing_t,
            "stable_times": list(self._stable_times),
            "peak_force": self._peak_force,
            "peak_touchdown": self._peak_touchdown,
            "reached": self._reached,
            "hole_fall": self._hole_fall,
            "scan_obs": self._scan_obs.tolist(),
            "scanner": self.scanner.get_state(),
            "scan_rng": self._scan_rng.bit_generator.state,
        }
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        super().set_state(state)
        p = state["parkour"]
        if p["course_seed"] != self._course_seed or p["difficulty"] != self._terrain.difficulty:
            self.set_difficulty(p["difficulty"])
            self._load_course(p["course_seed"])
        self._contact = dict(p["contact"])
        self._airborne = bool(p["airborne"])
        self._sole_z = dict(p["sole_z"])
        self._sole_vz = dict(p["sole_vz"])
        self._crossing = dict(p["crossing"])
        self._events = {**p["events"], "touchdown": list(p["events"]["touchdown"])}
        self._clear_now = dict(p["clear_now"])
        self._max_x = float(p["max_x"])
        self._min_clearance = float(p["min_clearance"])
        self._crossings = int(p["crossings"])
        self._landings = int(p["landings"])
        self._landing_t = p["landing_t"]
        self._stable_times = list(p["stable_times"])
        self._peak_force = float(p["peak_force"])
        self._peak_touchdown = float(p["peak_touchdown"])
        self._reached = bool(p["reached"])
        self._hole_fall = bool(p["hole_fall"])
        self._scan_obs = np.array(p["scan_obs"])
        # re-point the scanner at this course and generator, then put its delay buffer and the noise back
        self.scanner.reset(self.course, self._scan_rng, np.zeros(3), 0.0)
        self.scanner.set_state(p["scanner"])
        self._scan_rng.bit_generator.state = p["scan_rng"]


class DifficultyCurriculum:
    """The product's difficulty rule for data collection and RL: up ``step`` once the success rate over the
    last ``window`` episodes at the current level is at least ``promote_at`` (70%), down ``step`` on a failure
    that leaves that rate below ``demote_below`` (judged after ``min_episodes`` at the level, so that one
    early failure does not throw a level away); each change starts the window afresh.

    ``update(success)`` records one episode and returns the next episode's difficulty; ``curve`` holds one
    entry per episode (episode, difficulty, success) for the report.
    """

    def __init__(
        self,
        start: float = 0.0,
        step: float = 0.05,
        window: int = 10,
        promote_at: float = 0.7,
        demote_below: float = 0.5,
        min_episodes: int = 4,
        low: float = 0.0,
        high: float = 1.0,
    ) -> None:
        if not 0.0 <= low <= start <= high <= 1.0:
            raise ValueError(f"need 0 <= low <= start <= high <= 1, got {low}, {start}, {high}")
        if step <= 0 or window < 1 or not 0 < promote_at <= 1 or not 0 <= demote_below <= promote_at:
            raise ValueError(
                "need step > 0, window >= 1, 0 < promote_at <= 1 and 0 <= demote_below <= promote_at"
            )
        if not 1 <= min_episodes <= window:
            raise ValueError(f"min_episodes must be in [1, window], got {min_episodes}")
        self.difficulty = float(start)
        self.step, self.window = float(step), int(window)
        self.promote_at, self.demote_below, self.min_episodes = (
            float(promote_at),
            float(demote_below),
            min_episodes,
        )
        self.low, self.high = float(low), float(high)
        self._recent: deque[bool] = deque(maxlen=self.window)
        self.curve: list[dict[str, Any]] = []

    @property
    def success_rate(self) -> float:
        """Success rate over the episodes of the window (0 before any)."""
        return sum(self._recent) / len(self._recent) if self._recent else 0.0

    def update(self, success: bool) -> float:
        """Record one episode at the current difficulty; returns the next episode's difficulty."""
        self._recent.append(bool(success))
        self.curve.append(
            {"episode": len(self.curve), "difficulty": self.difficulty, "success": bool(success)}
        )
        rate = self.success_rate
        new = self.difficulty
        if len(self._recent) == self.window and rate >= self.promote_at:
            new = min(self.high, self.difficulty + self.step)
        elif not success and len(self._recent) >= self.min_episodes and rate < self.demote_below:
            new = max(self.low, self.difficulty - self.step)
        if new != self.difficulty:
            self.difficulty = round(new, 6)
            self._recent.clear()
        return self.difficulty

    def as_dict(self) -> dict[str, Any]:
        """Settings, the final difficulty and the curve (JSON-serializable)."""
        return {
            "step": self.step,
            "window": self.window,
            "promote_at": self.promote_at,
            "demote_below": self.demote_below,
            "min_episodes": self.min_episodes,
            "final_difficulty": self.difficulty,
            "curve": list(self.curve),
        }


__all__ = ["DifficultyCurriculum", "ParkourConfig", "ParkourTask"]
