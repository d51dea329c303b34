"""Pour: the right arm pours "water" from a pitcher into a cup that the left arm holds.

Gymnasium id ``sim_tasks/Pour-v0``; embodiments of the ``aloha`` family (default ``aloha``).

Water is a particle proxy: ``n_particles`` frictionless spheres (condim 1) that collide with each other,
with the container walls and with the table, never with the arms. Each particle stands for
``full_volume_ml / n_particles`` ml (defaults: 60 particles, a full pitcher is 500 ml, so 8.3 ml each;
the cup holds ``cup_capacity_ml`` = 250 ml). Unless ``particle_radius_m`` is given, the radius scales
with the count so that any count fills the pitcher to the same level (6.5 mm at 60 particles).

Both containers are open boxes (floor + four walls, ``assets/pour.xml``). A particle is *in* a
container when its centre lies inside the container's inner box, tested in the container's own frame
(so the test holds while the pitcher is tilted); *spilled* particles are those in neither.

Observation (``environment_state``, 15 values):

| names                                             | meaning                                              |
|---------------------------------------------------|------------------------------------------------------|
| ``pitcher_x, pitcher_y, pitcher_z``               | pitcher origin (centre of its outer bottom), m       |
| ``pitcher_tilt``                                  | angle between the pitcher's axis and world up, rad   |
| ``pitcher_yaw``                                   | heading of the pitcher's x axis (its tilt axis), rad |
| ``cup_x, cup_y, cup_z``                           | cup origin (centre of its outer bottom), m           |
| ``cup_yaw``                                       | heading of the cup's x axis, rad                     |
| ``water_in_pitcher, water_in_cup, water_spilled`` | fractions of all particles (sum 1)                   |
| ``water_x, water_y, water_z``                     | centroid of all particles, m                         |

Positions are in the world frame. With ``time_state`` (off by default) a 16th value follows: ``time_s``, the
seconds since the episode began (the expert's motion is timed, not triggered: its tilt starts on the same
step in every demo). Measured on a Diffusion policy it did not cure the stall that fails a fifth of its
episodes (README, "Policy matrix benchmark"): the stall follows a poor grasp and carry.

The cup's tilt is left out on purpose: the demos keep the cup upright, so it would be a near-constant
feature that per-feature normalization blows up (the lesson of CubeTransfer-v1).

Randomization: the pitcher (in reach of the right arm) and the cup (in reach of the left arm) are
placed uniformly in their x/y ranges on the table, upright, with yaw drawn from their yaw ranges; the
particles start on a jittered lattice inside the pitcher.

Reward (sum of terms): ``holding_pitcher`` 0.25 and ``holding_cup`` 0.25 while the gripper touches
its container off the table, ``water_in_cup`` (fraction of particles in the cup), ``spill``
(-2 x fraction spilled). The scales are config fields (``reward_<term>``; defaults as given).

Metrics (``evaluate``): ``in_cup_ml``, ``spilled_ml``, ``poured_ml`` (left the pitcher),
``accuracy`` = in cup / (in cup + spilled) (0 when nothing has left the pitcher), ``spill_event``
(spilled > ``spill_event_ml``), ``cup_dropped``, ``pitcher_dropped``, ``max_tilt_rad``.

Success: accuracy > ``min_accuracy`` (0.9), in cup >= ``min_poured_ml`` (100 ml, so that pouring
nothing is not success), the cup never dropped, and the pour finished: the pitcher back upright
(tilt < ``upright_tilt_rad``) and the cup standing upright on the table. Requiring the finished state
keeps a mid-pour moment (when "any step succeeded" is how episodes are scored) from counting.

Failure tags: ``overshoot`` (more than the cup's capacity left the pitcher, or the pitcher tilted past
``overshoot_tilt_rad``), ``grasp_slip`` (the pitcher or the cup fell from its gripper, or the cup tipped
over), ``temporal_desync`` (the pitcher tilted past ``desync_tilt_rad``, the pour-start angle, while its
lip was not above the cup's mouth, i.e. pouring before the cup is in place or after it left), ``stalled``
(the episode's last step came and the pitcher had never tilted past ``desync_tilt_rad``, nothing dropped:
the pour never started; about half the failures of a Diffusion policy measured on pour).

The expert's tilt schedule (``tilt_schedule_rad``, default 30 -> 60 -> 75 degrees), tilt speed and
holds are config fields too, so that a variant of the task carries them into recording.

Version history: v0 — first release.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from sim_tasks.checks import at_least, positive, within
from sim_tasks.embodiments.base import Embodiment
from sim_tasks.geometry import quat_to_mat, tilt_of, yaw_of, yaw_quat
from sim_tasks.registry import embodiments_in_family
from sim_tasks.tasks.base import (
    StepResult,
    Task,
    TaskConfig,
    joint_address,
    place_free_body,
    sample_planar_pose,
)
from sim_tasks.tasks.contacts import contact_codes, geom_lut, touching

#: particle count and radius that the default pitcher fill was sized for
REFERENCE_PARTICLES, REFERENCE_RADIUS_M = 60, 0.0065
#: container geoms: floor, then the walls at -y, +y, -x, +x of the container frame
PITCHER_GEOMS = ("pitcher_floor", "pitcher_lip", "pitcher_back", "pitcher_side_nx", "pitcher_side_px")
CUP_GEOMS = ("cup_floor", "cup_wall_ny", "cup_wall_py", "cup_wall_nx", "cup_wall_px")

_PITCHER, _CUP, _TABLE, _LEFT, _RIGHT = 1, 2, 4, 8, 16
#: collision bit of the water; a geom with it in its conaffinity collides with particles
WATER_BIT = 2


@dataclass(frozen=True)
class PourConfig(TaskConfig):
    """Water proxy, placement ranges (m, rad), the expert's tilt schedule and the success thresholds."""

    episode_steps: int = 760
    n_particles: int = within(1, 400, default=REFERENCE_PARTICLES)
    #: None: scaled with the count so the pitcher's fill level does not change
    particle_radius_m: float | None = None
    full_volume_ml: float = positive(500.0)
    cup_capacity_ml: float = positive(250.0)
    #: total mass of the water proxy (lighter than 500 ml of water: the grippers hold by friction)
    water_mass_kg: float = positive(0.25)
    pitcher_x_range_m: tuple[float, float] = (0.08, 0.14)
    pitcher_y_range_m: tuple[float, float] = (0.06, 0.14)
    pitcher_yaw_range_rad: tuple[float, float] = (-0.2, 0.2)
    cup_x_range_m: tuple[float, float] = (-0.14, -0.08)
    cup_y_range_m: tuple[float, float] = (-0.14, -0.06)
    cup_yaw_range_rad: tuple[float, float] = (-0.2, 0.2)
    # --- the expert's pour (read by PourExpert from env.task.config)
    tilt_schedule_rad: tuple[float, ...] = (0.5236, 1.0472, 1.309)
    #: mean angular speed of each tilt step
    tilt_speed_rad_s: float = positive(0.6)
    #: pause at each intermediate angle of the schedule
    tilt_pause_s: float = at_least(0, default=0.2)
    #: hold at the last angle while the water runs out
    pour_hold_s: float = at_least(0, default=1.5)
    # --- success and failure thresholds
    min_accuracy: float = within(0, 1, default=0.9, open_high=True)
    min_poured_ml: float = 100.0
    spill_event_ml: float = at_least(0, default=10.0)
    upright_tilt_rad: float = positive(0.35)
    overshoot_tilt_rad: float = positive(1.66)
    desync_tilt_rad: float = positive(0.45)
    #: how far (m) beyond the cup's inner walls the lip may be and still count as above the mouth
    desync_margin_m: float = 0.01
    # --- reward scales: each term is its scale times its quantity (see the module docstring)
    reward_holding_pitcher: float = 0.25
    reward_holding_cup: float = 0.25
    reward_water_in_cup: float = 1.0
    reward_spill: float = -2.0
    #: add ``time_s`` (seconds since the episode began) to the env state
    time_state: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.particle_radius_m is not None:
            self.check_within("particle_radius_m", 0.002, 0.012)
        if not self.tilt_schedule_rad or list(self.tilt_schedule_rad) != sorted(self.tilt_schedule_rad):
            raise ValueError(f"tilt_schedule_rad must be increasing angles, got {self.tilt_schedule_rad}")
        if not 0 < self.tilt_schedule_rad[-1] < np.pi / 2 + 0.5:
            raise ValueError(
                f"the last tilt angle must be in (0, pi/2 + 0.5), got {self.tilt_schedule_rad[-1]}"
            )
        if not 0 < self.min_poured_ml <= min(self.cup_capacity_ml, self.full_volume_ml):
            raise ValueError(
                "min_poured_ml must be positive and at most cup_capacity_ml and full_volume_ml, "
                f"got {self.min_poured_ml}"
            )

    @property
    def radius_m(self) -> float:
        """The particle radius in use."""
        if self.particle_radius_m is not None:
            return self.particle_radius_m
        return REFERENCE_RADIUS_M * (REFERENCE_PARTICLES / self.n_particles) ** (1.0 / 3.0)

    @property
    def particle_ml(self) -> float:
        """Volume one particle stands for."""
        return self.full_volume_ml / self.n_particles


@dataclass(frozen=True)
class Container:
    """Inner box of an open container in its own frame: half sizes in x/y, floor top and rim heights."""

    half_x: float
    half_y: float
    floor_z: float
    rim_z: float

    def inside(self, local: np.ndarray) -> np.ndarray:
        """Which points (N, 3) in the container frame lie inside the inner box."""
        return (
            (np.abs(local[:, 0]) < self.half_x)
            & (np.abs(local[:, 1]) < self.half_y)
            & (local[:, 2] > self.floor_z)
            & (local[:, 2] < self.rim_z)
        )


def container_from_model(model: mujoco.MjModel, geoms: tuple[str, ...]) -> Container:
    """The inner box spanned by a floor and four walls (ordered as PITCHER_GEOMS / CUP_GEOMS)."""
    floor, _ny, py, _nx, px = (model.geom(g).id for g in geoms)
    pos, size = model.geom_pos, model.geom_size
    return Container(
        half_x=float(pos[px][0] - size[px][0]),
        half_y=float(pos[py][1] - size[py][1]),
        floor_z=float(pos[floor][2] + size[floor][2]),
        rim_z=float(pos[py][2] + size[py][2]),
    )


def settled_fill(
    box: Container, radius: float, n: int, mass: float, solref: np.ndarray, solimp: np.ndarray
) -> np.ndarray:
    """Particle centres (n, 3) at rest in ``box``, in the container frame.

    The particles are dropped from a loose lattice into a copy of the container with walls tall
    enough to hold the lattice, and simulated until they settle: every episode then starts with
    the water at rest instead of a lattice collapsing in the first second (a lattice that starts
    inside the real walls would not fit: loose packing is taller than settled packing).
    """
    gap = 2 * radius + 0.0006
    nx = max(1, int((2 * box.half_x - 0.0004) // gap))
    ny = max(1, int((2 * box.half_y - 0.0004) // gap))
    layer, cell = np.divmod(np.arange(n), nx * ny)
    ix, iy = np.divmod(cell, ny)
    # fixed jitter breaks the lattice's symmetry so the pile collapses into a random packing at once
    jitter = np.random.default_rng(0).uniform(-3e-4, 3e-4, (n, 2))
    x = (ix - (nx - 1) / 2) * gap + jitter[:, 0]
    y = (iy - (ny - 1) / 2) * gap + jitter[:, 1]
    z = box.floor_z + radius + 0.0003 + layer * gap
    wall_h = float(z.max()) + 2 * radius
    t = 0.005
    sref, simp = " ".join(map(str, solref)), " ".join(map(str, solimp))
    walls = [
        ((box.half_x + 2 * t, box.half_y + 2 * t, box.floor_z / 2), (0, 0, box.floor_z / 2)),
        ((box.half_x + 2 * t, t, wall_h / 2), (0, -box.half_y - t, wall_h / 2)),
        ((box.half_x + 2 * t, t, wall_h / 2), (0, box.half_y + t, wall_h / 2)),
        ((t, box.half_y, wall_h / 2), (-box.half_x - t, 0, wall_h / 2)),
        ((t, box.half_y, wall_h / 2), (box.half_x + t, 0, wall_h / 2)),
    ]
    geoms = "".join(
        f'<geom type="box" size="{sx} {sy} {sz}" pos="{px} {py} {pz}"/>'
        for (sx, sy, sz), (px, py, pz) in walls
    )
    bodies = "".join(
        f'<body pos="{a} {b} {c}"><freejoint/><geom type="sphere" size="{radius}" mass="{mass}" condim="1" '
        f'solref="{sref}" solimp="{simp}"/></body>'
        for a, b, c in zip(x, y, z, strict=True)
    )
    xml = f'<mujoco><option timestep="0.002" solver="CG"/><worldbody>{geoms}{bodies}</worldbody></mujoco>'
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, 600)
    pos = data.xpos[1:].copy()
    if pos[:, 2].max() + radius > box.rim_z:
        raise ValueError(
            f"{n} particles of radius {radius * 1000:.1f} mm do not fit in the pitcher "
            f"(settled top {1000 * (pos[:, 2].max() + radius):.0f} mm > rim {1000 * box.rim_z:.0f} mm)"
        )
    return pos


class PourTask(Task[PourConfig]):
    """Right arm pours from the pitcher into the cup held by the left arm; both are put down after."""

    name = "pour"
    version = 0
    description = "Pour water from the pitcher into the cup held by the other arm without spilling."
    supported_embodiments = embodiments_in_family("aloha")

    # ----- scene -----
    def build(self, spec: mujoco.MjSpec) -> None:
        c = self.config
        # CG solves this scene's contact problem ~10x faster than Newton: Newton factorizes a dense
        # Hessian over every particle's six dofs (nv ~ 400), CG only needs sparse products.
        spec.option.solver = mujoco.mjtSolver.mjSOL_CG
        # Soft friction lets a loaded grasp creep: with pyramidal cones the pitcher slid ~1.5 cm down
        # the fingers during a 1.5 s carry. Elliptic cones with impratio 10 (stiffer friction than
        # normal response) hold it within a millimetre; the particles are frictionless, so the cone
        # type only costs on the few gripper contacts.
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = 10.0
        # spilled water lands on the table instead of falling forever
        table = spec.geom("table")
        table.conaffinity = table.conaffinity | WATER_BIT
        default = spec.find_default("particle")
        mass = c.water_mass_kg / c.n_particles
        for i in range(c.n_particles):
            body = spec.worldbody.add_body(name=f"particle{i}", pos=[0.0, 0.0, -0.5 - 0.05 * i])
            body.add_freejoint(name=f"particle{i}_joint")
            geom = body.add_geom(default=default, name=f"particle{i}")
            geom.size = [c.radius_m, 0.0, 0.0]
            geom.mass = mass

    def bind(self, model: mujoco.MjModel, embodiment: Embodiment) -> None:
        n = self.config.n_particles
        self.pitcher = container_from_model(model, PITCHER_GEOMS)
        self.cup = container_from_model(model, CUP_GEOMS)
        lip = model.geom("pitcher_lip").id
        #: thickness of the cup's walls (m)
        self.cup_wall_m = float(2 * model.geom_size[model.geom("cup_wall_py").id][1])
        self._lip = np.array([0.0, model.geom_pos[lip][1] - model.geom_size[lip][1], self.pitcher.rim_z])
        self._pitcher_qadr, self._pitcher_dofadr = joint_address(model, "pitcher_joint")
        self._cup_qadr, self._cup_dofadr = joint_address(model, "cup_joint")
        qadr = np.array([model.joint(f"particle{i}_joint").qposadr[0] for i in range(n)])
        dofadr = np.array([model.joint(f"particle{i}_joint").dofadr[0] for i in range(n)])
        self._particle_pos_idx = qadr[:, None] + np.arange(3)
        self._particle_quat_idx = qadr[:, None] + np.arange(3, 7)
        self._particle_dof_idx = dofadr[:, None] + np.arange(6)
        self._lut = geom_lut(
            model,
            {
                _PITCHER: [model.geom(g).id for g in PITCHER_GEOMS],
                _CUP: [model.geom(g).id for g in CUP_GEOMS],
                _TABLE: model.geom("table").id,
                _LEFT: embodiment.effector_geoms("left"),
                _RIGHT: embodiment.effector_geoms("right"),
            },
        )
        p0 = model.geom("particle0").id
        self._fill = settled_fill(
            self.pitcher,
            self.config.radius_m,
            n,
            float(model.body_mass[model.geom_bodyid[p0]]),
            model.geom_solref[p0],
            model.geom_solimp[p0],
        )
        self._reset_episode_state()

    def _reset_episode_state(self) -> None:
        self._max_tilt = 0.0
        self._steps = 0
        self._lifted = {"pitcher": False, "cup": False}
        self._air_steps = {"pitcher": 0, "cup": 0}
        self._dropped = {"pitcher": False, "cup": False}

    # ----- episode -----
    def initialize_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator
    ) -> None:
        c = self.config
        poses = {}
        for obj, qadr, dofadr, xr, yr, yawr in (
            ("pitcher", self._pitcher_qadr, self._pitcher_dofadr, c.pitcher_x_range_m, c.pitcher_y_range_m,
             c.pitcher_yaw_range_rad),
            ("cup", self._cup_qadr, self._cup_dofadr, c.cup_x_range_m, c.cup_y_range_m, c.cup_yaw_range_rad),
        ):  # fmt: skip
            x, y, yaw = sample_planar_pose(rng, xr, yr, yawr)
            pos, quat = np.array([x, y, 0.0]), yaw_quat(yaw)
            place_free_body(data, qadr, dofadr, pos, quat)
            poses[obj] = (pos, quat_to_mat(quat))
        pos, mat = poses["pitcher"]
        data.qpos[self._particle_pos_idx] = pos + self._fill @ mat.T
        data.qpos[self._particle_quat_idx] = (1.0, 0.0, 0.0, 0.0)
        data.qvel[self._particle_dof_idx] = 0.0
        self._reset_episode_state()

    # ----- geometry -----
    def particle_positions(self, data: mujoco.MjData) -> np.ndarray:
        """World positions (N, 3) of the particle centres."""
        return data.qpos[self._particle_pos_idx]

    def pitcher_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Pitcher origin (3,) and rotation matrix (3, 3)."""
        q = self._pitcher_qadr
        return data.qpos[q : q + 3].copy(), quat_to_mat(data.qpos[q + 3 : q + 7])

    def cup_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Cup origin (3,) and rotation matrix (3, 3)."""
        q = self._cup_qadr
        return data.qpos[q : q + 3].copy(), quat_to_mat(data.qpos[q + 3 : q + 7])

    def lip_point(self) -> np.ndarray:
        """The pitcher's pouring edge (top of the -y wall, outer face) in the pitcher frame."""
        return self._lip.copy()

    #: the last classification and the qpos it was made from (see ``classify``)
    _classified: tuple[bytes, np.ndarray, np.ndarray] | None = None

    def classify(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Boolean masks (N,) of the particles in the pitcher and in the cup (read-only arrays)."""
        # A step asks for them four times (bookkeeping, reward, metrics, observation). They depend on qpos
        # alone, so the last answer is reused while qpos is bit-identical: the same result as recomputing.
        key = data.qpos.tobytes()
        if self._classified is not None and self._classified[0] == key:
            return self._classified[1], self._classified[2]
        pts = self.particle_positions(data)
        ppos, pmat = self.pitcher_pose(data)
        cpos, cmat = self.cup_pose(data)
        in_pitcher = self.pitcher.inside((pts - ppos) @ pmat)
        in_cup = self.cup.inside((pts - cpos) @ cmat) & ~in_pitcher
        in_pitcher.flags.writeable = False
        in_cup.flags.writeable = False
        self._classified = (key, in_pitcher, in_cup)
        return in_pitcher, in_cup

    def _lip_above_cup(self, data: mujoco.MjData) -> bool:
        ppos, pmat = self.pitcher_pose(data)
        cpos, cmat = self.cup_pose(data)
        lip = (ppos + pmat @ self.lip_point() - cpos) @ cmat
        m = self.config.desync_margin_m
        return bool(
            abs(lip[0]) < self.cup.half_x + m
            and abs(lip[1]) < self.cup.half_y + m
            and lip[2] > self.cup.rim_z
        )

    # ----- observations -----
    @property
    def environment_state_names(self) -> list[str]:
        return [
            "pitcher_x",
            "pitcher_y",
            "pitcher_z",
            "pitcher_tilt",
            "pitcher_yaw",
            "cup_x",
            "cup_y",
            "cup_z",
            "cup_yaw",
            "water_in_pitcher",
            "water_in_cup",
            "water_spilled",
            "water_x",
            "water_y",
            "water_z",
            *(["time_s"] if self.config.time_state else []),
        ]

    def environment_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        ppos, pmat = self.pitcher_pose(data)
        cpos, cmat = self.cup_pose(data)
        in_pitcher, in_cup = self.classify(data)
        n = self.config.n_particles
        fp, fc = in_pitcher.sum() / n, in_cup.sum() / n
        centroid = self.particle_positions(data).mean(axis=0)
        clock = [self._steps / self.config.control_hz] if self.config.time_state else []
        water = [fp, fc, 1.0 - fp - fc, *centroid]
        return np.array(
            [*ppos, tilt_of(pmat), yaw_of(pmat), *cpos, yaw_of(cmat), *water, *clock],
            dtype=np.float32,
        )

    # ----- episode bookkeeping, reward, success -----
    def _holding(self, data: mujoco.MjData) -> dict[str, bool]:
        codes = contact_codes(data, self._lut)
        return {"pitcher": touching(codes, _PITCHER, _RIGHT), "cup": touching(codes, _CUP, _LEFT)}

    def after_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        c = self.config
        held = self._holding(data)
        poses = {"pitcher": self.pitcher_pose(data), "cup": self.cup_pose(data)}
        for obj, (pos, mat) in poses.items():
            height = pos[2]
            if held[obj] and height > 0.02:
                self._lifted[obj] = True
            # off the table and out of the gripper: falling (a short contact flicker is tolerated)
            in_air = self._lifted[obj] and not held[obj] and height > 0.01
            self._air_steps[obj] = self._air_steps[obj] + 1 if in_air else 0
            tipped = not held[obj] and tilt_of(mat) > 0.6
            if self._air_steps[obj] >= 5 or tipped:
                self._dropped[obj] = True
                self.tag_failure("grasp_slip")
        tilt = tilt_of(poses["pitcher"][1])
        self._max_tilt = max(self._max_tilt, tilt)
        if tilt > c.overshoot_tilt_rad:
            self.tag_failure("overshoot")
        in_pitcher, _ = self.classify(data)
        if (c.n_particles - int(in_pitcher.sum())) * c.particle_ml > c.cup_capacity_ml:
            self.tag_failure("overshoot")
        if tilt > c.desync_tilt_rad and not self._lip_above_cup(data):
            self.tag_failure("temporal_desync")
        self._steps += 1
        # the last step (the env truncates after it): a pour that never started, with no drop to explain it
        started = self._max_tilt > c.desync_tilt_rad
        if self._steps >= c.episode_steps and not started and not any(self._dropped.values()):
            self.tag_failure("stalled")

    def reward_terms(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        return self._reward_terms(data, self._holding(data), *self.classify(data))

    def _reward_terms(
        self, data: mujoco.MjData, held: dict[str, bool], in_pitcher: np.ndarray, in_cup: np.ndarray
    ) -> dict[str, float]:
        c = self.config
        n = c.n_particles
        spilled = n - int(in_pitcher.sum()) - int(in_cup.sum())
        return {
            "holding_pitcher": c.reward_holding_pitcher
            * float(held["pitcher"] and self.pitcher_pose(data)[0][2] > 0.02),
            "holding_cup": c.reward_holding_cup * float(held["cup"] and self.cup_pose(data)[0][2] > 0.02),
            "water_in_cup": c.reward_water_in_cup * float(in_cup.sum()) / n,
            "spill": c.reward_spill * spilled / n,
        }

    def metrics_from_counts(self, in_pitcher: int, in_cup: int) -> dict[str, float]:
        """Volumes and accuracy from particle counts."""
        c = self.config
        spilled = c.n_particles - in_pitcher - in_cup
        poured = in_cup + spilled
        return {
            "in_cup_ml": in_cup * c.particle_ml,
            "spilled_ml": spilled * c.particle_ml,
            "poured_ml": poured * c.particle_ml,
            "accuracy": in_cup / poured if poured else 0.0,
        }

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        return self._metrics(data, *self.classify(data))

    def step_result(self, model: mujoco.MjModel, data: mujoco.MjData) -> StepResult:
        masks = self.classify(data)
        return StepResult(
            self._metrics(data, *masks),
            self._reward_terms(data, self._holding(data), *masks),
            self.failure_tags(model, data),
        )

    def _metrics(self, data: mujoco.MjData, in_pitcher: np.ndarray, in_cup: np.ndarray) -> dict[str, Any]:
        c = self.config
        m = self.metrics_from_counts(int(in_pitcher.sum()), int(in_cup.sum()))
        ppos, pmat = self.pitcher_pose(data)
        cpos, cmat = self.cup_pose(data)
        finished = tilt_of(pmat) < c.upright_tilt_rad and cpos[2] < 0.01 and tilt_of(cmat) < 0.2
        success = (
            m["accuracy"] > c.min_accuracy
            and m["in_cup_ml"] >= c.min_poured_ml - 1e-9  # counts times ml per particle: float round-off
            and not self._dropped["cup"]
            and finished
        )
        return {
            "success": bool(success),
            **m,
            "spill_event": m["spilled_ml"] > c.spill_event_ml,
            "cup_dropped": self._dropped["cup"],
            "pitcher_dropped": self._dropped["pitcher"],
            "max_tilt_rad": max(self._max_tilt, tilt_of(pmat)),
        }


    def get_state(self) -> dict[str, Any]:
        return {
            **super().get_state(),
            "max_tilt": self._max_tilt,
            "steps": self._steps,
            "lifted": dict(self._lifted),
            "air_steps": dict(self._air_steps),
            "dropped": dict(self._dropped),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self._max_tilt = float(state["max_tilt"])
        self._steps = int(state.get("steps", 0))
        super().set_state(state)
        self._lifted = dict(state["lifted"])
        self._air_steps = dict(state["air_steps"])
        self._dropped = dict(state["dropped"])
