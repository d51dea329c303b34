"""Towel folding: both arms grasp a flexcomp cloth towel, lift, fold and release it (half, triangle, quarter).

Gymnasium id ``sim_tasks/TowelFold-v0``; embodiments of the ``aloha`` family (a parallel gripper on
each effector; default ``aloha``). Choose the fold with the task option
``fold_type`` (``half`` default, ``triangle``, ``quarter``).

Scene: a square towel (default 30 x 30 cm, 50 g, 9 x 9 vertices) built in ``build`` as a MuJoCo
``flexcomp`` grid (dim 2, one body with three slide joints per vertex, named ``towel_<i>``, i = ix * n + iy)
with 2-D stretch elasticity and no bending stiffness (a limp towel). The flex has no collisions of its
own: each vertex body carries a small sphere (radius ``vertex_radius_m``, invisible) that collides with
the table only. MuJoCo keeps at most 50 contacts per geom pair, so element contacts between the flex and
the table let half of a 10 x 10 cloth sink ~1 cm into the table; one sphere per vertex is one pair per
vertex (no cap) and ~2x cheaper. The cloth neither collides with itself (a fold's top layer lies in the
bottom layer's plane) nor with the arms: fingers and cloth meet only through the grasp below.

Grasp model (part of this task's physics; policies reach it only through the gripper action): two fingers
closing on a thin cloth lying flat do not lift it in MuJoCo, so a grasp is an explicit tie. When a
gripper closes (its finger slide drops below ``pinch_opening_m``, i.e. a gap under 2.4 cm) the vertices
that lie between the two fingers' inner faces (|y| < slide in the gripper frame), within the fingers'
height (|z| <= 8 mm + radius) and along the finger length near the tips are tied, nearest to the finger
midline first and at most ``grasp_vertices`` per gripper, to the gripper body by ``connect`` equality
constraints switched on through ``data.eq_active``, each anchored where the vertex is at that moment.
The tie releases when the gripper opens again (slide above ``release_opening_m``) or when the cloth is
pulled more than ``slip_distance_m`` out of the anchor (a slip). The constraints are pre-allocated slots
(``grasp_vertices`` per gripper) whose vertex id and anchors are written at run time; those model fields
travel with ``get_state`` / ``set_state``; ``eq_active`` is part of MuJoCo's integration state.

Towel frame: the towel's local (u, v) coordinates span [-L/2, L/2]^2; +v is the far edge (away from
the top camera) at yaw 0. Reset places the towel flat with its centre uniform in ``center_x_range_m`` x
``center_y_range_m`` and yaw ``base_yaw + U(yaw_range_rad)``; base yaw is 0 for ``half`` / ``quarter``
and -45 degrees for ``triangle`` (a diamond: the corner to move is the far one, its target the near one,
so each hand stays on its own side of the table).

Folds: each step reflects the moving part of the towel onto the rest across a fold line (towel frame).

* ``half`` (top edge onto bottom edge): line v = 0; the left / right hand carries the far corner
  (-L/2, L/2) / (L/2, L/2) onto the near corner (-L/2, -L/2) / (L/2, -L/2). Ideal layout (u, -abs(v)).
* ``triangle`` (corner onto opposite corner): line u = v, along the grid's cell diagonals. The moving
  corner (-L/2, L/2) goes onto (L/2, -L/2). Two-hand strategy: each hand grasps one of the moving
  corner's two edges ``triangle_grasp_fraction`` (0.25) of the edge length from the corner (left hand
  on the edge u = -L/2, right hand on v = L/2; ~10 cm apart) and carries it to its mirror point, so
  the two hands hold the flap spread near its tip. Ideal layout (max(u, v), min(u, v)).
* ``quarter`` (half, then half again): the half fold, then the crease ends (+-L/2, 0) are carried onto
  the near edge (line v = -L/4): a four-layer strip L x L/4. The second fold runs the same way as the
  first because an arm cannot reach top-down across the table to fold the strip left onto right.

Fold lines on rows are snapped to the nearest vertex row (a mesh creases only along its edges); they
are exact when ``resolution - 1`` is a multiple of 4, hence the default of 9 x 9 vertices.

Observation (``environment_state``, 32 values, the same at every resolution): positions (x, y, z, m,
world) of the four corners ``corner_{nl,nr,fr,fl}`` (near/far = -v/+v, left/right = -u/+u), of the four
edge midpoints ``edge_{near,right,far,left}`` (the mean of the two middle vertices for an even
resolution), the tool points ``{left,right}_tool``, and ``{left,right}_grasp`` (1 while that gripper
holds cloth, else 0).

Metrics (``evaluate``): ``fold_score`` in [0, 1]: the vertex positions are rigidly aligned in the table
plane (2-D Procrustes) to the ideal folded layout F; the mean 3-D distance between each vertex and its
ideal place (ideal height: the towel's rest height), ``mate_distance_m``, is normalized by the same
quantity for the flat towel: score = clip(1 - mean / mean_flat, 0, 1), so 1 is a perfect fold and 0 an
unfolded towel anywhere on the table. ``corner_error_m``: the mean of that distance over the grasp points
(the grasped corners and their target corners). ``covered_area_ratio``: area of the convex hull of the
vertices projected on the table over the flat area (flat 1.0; half and triangle 0.5; quarter 0.25).
``phase``, ``fold_step``, ``grasped_vertices``, ``max_strain`` (the largest edge stretch so far, relative).

Success: ``fold_score >= success_score`` (default 0.8) with both grippers released: no grasp constraint
active and both grippers open (finger slide >= ``release_opening_m``).

Phases, per hand and fold step: ``approach`` (0, nothing held), ``grasp`` (1, cloth tied), ``lift``
(2, a held vertex above ``lift_height_m``), ``fold`` (3, a held vertex carried more than half-way from
where it was grasped to its ideal place), ``release`` (4, let go after the fold phase). ``phase`` is
the lower of the two hands' phases in the current step, plus 5 per completed step (quarter: 0..9).

Reward terms (sum = reward): ``grasp``, ``lift``, ``fold``, ``release`` (1 each once ``phase`` has reached
it in the current step; for quarter, a completed first step counts all four) and ``fold_score``.

Failure tags: ``grasp_slip``: a hand let go while its held vertex was more than ``slip_height_m`` above
the table (the corner fell instead of being laid down), or the cloth was pulled more than
``slip_distance_m`` out of a grasp. ``temporal_desync``: in a fold step the two hands engaged their
grasps, or released them, more than ``desync_s`` apart; or while both held cloth their held vertices'
heights differed by more than ``desync_height_m``; or, while both held cloth, the two hands' speed ratio
left [1 / r, r] (r = ``desync_speed_ratio``, 2) for longer than ``desync_ratio_s`` (0.3 s) while the
faster one moved faster than ``desync_min_speed_mps`` (5 cm/s), each hand's speed being its tool's
displacement over the last ``desync_window_s`` (0.2 s): the two-handed lift, fold and lay need both
hands moving together, and one hand carrying the cloth while the other stands still drags it out of
the fold (the scripted expert's ratio stays under 1.1 whenever a hand moves faster than 5 cm/s).
``contact_collision``: the two grippers touched each other. ``overshoot``: a held vertex was carried more
than ``overshoot_m`` past its ideal place along its fold direction (folding too far), or a cloth edge was
stretched by more than ``max_strain`` (too hard).

Version history: v0 — first release.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from sim_tasks.checks import at_least, positive, within
from sim_tasks.embodiments.base import Embodiment, ParallelGripper
from sim_tasks.geometry import rot_z
from sim_tasks.registry import embodiments_in_family
from sim_tasks.tasks.base import StepResult, Task, TaskConfig, sample_planar_pose
from sim_tasks.tasks.contacts import contact_codes, geom_lut, touching

FOLD_TYPES = ("half", "triangle", "quarter")
PHASES = ("approach", "grasp", "lift", "fold", "release")
SIDES = ("left", "right")
#: control steps per episode when ``episode_steps`` is left at 0
DEFAULT_EPISODE_STEPS = {"half": 300, "triangle": 300, "quarter": 560}
#: base yaw of the towel per fold type (rad): the triangle fold lays it as a diamond
BASE_YAW = {"half": 0.0, "triangle": -np.pi / 4, "quarter": 0.0}
TOWEL = "towel"
#: collision bits: the vertex spheres collide with geoms whose conaffinity has this bit (the table only)
CLOTH_BIT = 2


@dataclass(frozen=True)
class TowelFoldConfig(TaskConfig):
    """Towel geometry and cloth parameters, placement ranges, grasp model and success threshold (SI units)."""

    #: 0 picks DEFAULT_EPISODE_STEPS[fold_type]
    episode_steps: int = 0
    fold_type: str = "half"
    towel_size_m: float = within(0.1, 0.4, default=0.30, note="(reach of both arms)")
    #: vertices per side of the square grid
    resolution: int = within(4, 32, default=9, note="vertices per side")
    towel_mass_kg: float = positive(0.05)
    vertex_radius_m: float = positive(0.003)
    #: 2-D stretch elasticity of the cloth (flexcomp <elasticity>)
    young_pa: float = positive(5.0e4)
    poisson: float = within(0, 0.5, default=0.2, open_high=True)
    thickness_m: float = positive(0.002)
    edge_damping: float = 0.01
    #: damping of every vertex slide joint (N s/m): air drag that keeps a hanging towel from swinging
    vertex_damping: float = 0.005
    #: physics timestep; the env runs control_dt / timestep substeps. 0 picks ``auto_timestep``: 2 ms up
    #: to 11 x 11 vertices, shorter above (a finer grid has lighter vertices on equally stiff edges)
    timestep_s: float = 0.0
    center_x_range_m: tuple[float, float] = (-0.04, 0.04)
    center_y_range_m: tuple[float, float] = (-0.05, 0.05)
    #: added to the fold type's base yaw
    yaw_range_rad: tuple[float, float] = (-0.3, 0.3)
    #: grasp model: tie when a gripper closes below this finger slide, untie when it opens above the other
    pinch_opening_m: float = 0.012
    release_opening_m: float = 0.016
    grasp_vertices: int = at_least(1, default=3)
    slip_distance_m: float = positive(0.015)
    success_score: float = within(0, 1, default=0.8, open_low=True)
    #: triangle fold: the grasp points sit this fraction of the edge length from the moving corner
    triangle_grasp_fraction: float = within(
        0, 0.5, default=0.25, open_low=True, open_high=True, note="of an edge"
    )
    #: phase and failure-tag thresholds (see the module docstring)
    lift_height_m: float = positive(0.03)
    slip_height_m: float = positive(0.05)
    desync_s: float = positive(0.6)
    desync_height_m: float = positive(0.06)
    #: temporal_desync from the hands' speeds while both hold cloth: each tool's speed is its displacement
    #: over the last ``desync_window_s``; a faster hand above ``desync_min_speed_mps`` moving more than
    #: ``desync_speed_ratio`` times as fast as the other for longer than ``desync_ratio_s`` is a desync
    desync_window_s: float = positive(0.2)
    desync_speed_ratio: float = 2.0
    desync_ratio_s: float = positive(0.3)
    desync_min_speed_mps: float = positive(0.05)
    overshoot_m: float = positive(0.04)
    max_strain: float = positive(0.3)

    def __post_init__(self) -> None:
        if self.fold_type not in FOLD_TYPES:
            raise ValueError(f"fold_type must be one of {', '.join(FOLD_TYPES)}, got {self.fold_type!r}")
        if self.episode_steps == 0:
            object.__setattr__(self, "episode_steps", DEFAULT_EPISODE_STEPS[self.fold_type])
        super().__post_init__()
        if self.timestep_s < 0:
            raise ValueError(f"timestep_s must be >= 0 (0: automatic), got {self.timestep_s}")
        if not 0 < self.pinch_opening_m < self.release_opening_m <= 0.04:
            raise ValueError("need 0 < pinch_opening_m < release_opening_m <= 0.04 (the finger travel)")
        if self.desync_speed_ratio <= 1.0:
            raise ValueError(f"desync_speed_ratio must be > 1, got {self.desync_speed_ratio}")


def auto_timestep(c: TowelFoldConfig) -> float:
    """A physics step that keeps the cloth stable: the highest stretch mode's frequency grows with the
    resolution (vertex mass ~ 1/n^2 on edges of the same stiffness), so the step shrinks ~ 1/n. Measured
    at the default cloth: 12 x 12 is stable at 2 ms, 14 x 14 diverges at 2 ms, 16 x 16 is stable at 1.5 ms."""
    # whole substeps per control step (so the control period stays exact), none longer than 2 ms, and
    # shorter ~ 11 / resolution above 11 x 11
    control_dt = 1.0 / c.control_hz
    base = int(np.ceil(control_dt / 0.002 - 1e-9))
    substeps = max(base, int(np.ceil(base * c.resolution / 11)))
    return control_dt / substeps


def towel_mjcf(c: TowelFoldConfig) -> str:
    """The flexcomp towel, centred on the origin at rest height, as a standalone MJCF string."""
    n, r = c.resolution, c.vertex_radius_m
    sp = c.towel_size_m / (n - 1)
    return f"""<mujoco model="towel">
  <worldbody>
    <flexcomp name="{TOWEL}" type="grid" count="{n} {n} 1" spacing="{sp:.6g} {sp:.6g} {sp:.6g}"
              pos="0 0 {r:.6g}" radius="{r:.6g}" dim="2" mass="{c.towel_mass_kg:.6g}" material="towel">
      <edge equality="false" damping="{c.edge_damping:.6g}"/>
      <elasticity young="{c.young_pa:.6g}" poisson="{c.poisson:.6g}" thickness="{c.thickness_m:.6g}"
                  elastic2d="stretch"/>
      <contact contype="0" conaffinity="0" selfcollide="none" internal="false"/>
    </flexcomp>
  </worldbody>
</mujoco>"""


def snap_to_row(v: float, size: float, n: int) -> float:
    """The grid row coordinate nearest ``v``; a tie goes to the higher row (a triangle mesh creases only
    along its edges, so a fold line between two rows cannot be laid flat)."""
    sp = size / (n - 1)
    k = np.floor((v + size / 2) / sp + 0.5 + 1e-9)
    return float(np.clip(k, 0, n - 1) * sp - size / 2)


def fold_steps(fold_type: str, size: float, n: int) -> list[tuple[np.ndarray, float]]:
    """Per fold step: (unit normal of the fold line in the towel frame, offset): a point x of the moving
    part (x . normal > offset) is reflected to x - 2 (x . normal - offset) normal.

    Half and quarter fold lines lie on vertex rows (snapped; exact when ``n - 1`` is a multiple of 4); the
    triangle's diagonal always passes through vertices.
    """
    h = size / 2
    up = np.array([0.0, 1.0])
    if fold_type == "triangle":
        # along the grid's own diagonals (flexcomp splits each cell from (i, j) to (i+1, j+1)): a fold line
        # across them could only bend inside triangles and stands up as a ridge
        return [(np.array([-1.0, 1.0]) / np.sqrt(2), 0.0)]
    first = snap_to_row(0.0, size, n)
    if fold_type == "half":
        return [(up, first)]
    return [(up, first), (up, snap_to_row((first - h) / 2, size, n))]


def reflect(points: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Fold ``points`` (N, 2) by one step: the moving side is reflected onto the other."""
    s = points @ normal - offset
    out = points.copy()
    moving = s > 0
    out[moving] -= 2 * s[moving, None] * normal
    return out


def ideal_layout(
    local: np.ndarray, fold_type: str, size: float, n: int, steps: int | None = None
) -> np.ndarray:
    """Towel-frame positions (N, 2) of the vertices after the first ``steps`` fold steps (all by default)."""
    out = local.copy()
    for normal, offset in fold_steps(fold_type, size, n)[:steps]:
        out = reflect(out, normal, offset)
    return out


def rigid_align_2d(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (2, 2) and translation t minimizing sum |R src + t - dst|^2 (Kabsch, no reflection)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    h = (src - cs).T @ (dst - cd)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    rot = vt.T @ np.diag([1.0, d]) @ u.T
    return rot, cd - rot @ cs


def hull_area(points: np.ndarray) -> float:
    """Area of the convex hull of 2-D points (monotone chain)."""
    # This runs every control step, so it avoids numpy's slow paths while computing exactly what the plain
    # version did: the distinct points in lexicographic order (np.unique(axis=0) gives the same rows in
    # the same order, 3x slower), and a chain on Python floats (the same IEEE double operations as on
    # numpy scalars, an order of magnitude faster per cross product).
    rounded = np.round(points, 6)
    ordered = rounded[np.lexsort((rounded[:, 1], rounded[:, 0]))]
    distinct = np.ones(len(ordered), dtype=bool)
    distinct[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    rows: list[list[float]] = ordered[distinct].tolist()
    if len(rows) < 3:
        return 0.0

    def chain(seq: list[list[float]]) -> list[list[float]]:
        out: list[list[float]] = []
        for p in seq:
            while len(out) >= 2:
                o, a = out[-2], out[-1]
                if (a[0] - o[0]) * (p[1] - o[1]) - (a[1] - o[1]) * (p[0] - o[0]) <= 0:
                    out.pop()
                else:
                    break
            out.append(p)
        return out

    hull = np.array(chain(rows)[:-1] + chain(rows[::-1])[:-1])
    x, y = hull[:, 0], hull[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


_LEFT, _RIGHT = 1, 2


class TowelFoldTask(Task[TowelFoldConfig]):
    """Fold a flexcomp towel with both arms (half, triangle or quarter); see the module docstring."""

    name = "towel_fold"
    version = 0
    description = "Fold the towel with both arms."
    supported_embodiments = embodiments_in_family("aloha")

    def __init__(self, config: TowelFoldConfig | None = None, **overrides: Any) -> None:
        # the base class copies the default config's fields, whose episode_steps is already resolved for
        # the default fold type: a fold_type override alone must pick its own episode length again
        if config is None and "fold_type" in overrides and "episode_steps" not in overrides:
            overrides["episode_steps"] = 0
        super().__init__(config, **overrides)

    # ----- scene -----
    def build(self, spec: mujoco.MjSpec) -> None:
        c = self.config
        spec.option.timestep = c.timestep_s or auto_timestep(c)
        towel = mujoco.MjSpec.from_string(towel_mjcf(c))
        spec.attach(towel, frame=spec.worldbody.add_frame(), prefix="")
        n = c.resolution
        for i in range(n * n):
            body = spec.body(f"{TOWEL}_{i}")
            for joint in body.joints:
                joint.damping = [c.vertex_damping, 0.0, 0.0]
            # the contact proxy of the vertex: massless, hidden (group 3), touches only CLOTH_BIT geoms
            body.add_geom(
                name=f"{TOWEL}_sphere_{i}",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[c.vertex_radius_m, 0.0, 0.0],
                mass=0.0,
                contype=CLOTH_BIT,
                conaffinity=0,
                condim=3,
                friction=[1.0, 0.005, 0.0001],
                group=3,
            )
        spec.geom("table").conaffinity |= CLOTH_BIT
        # grasp slots: connect(vertex body, gripper body), off until a gripper closes on the cloth; the
        # gripper body comes from the embodiment's vocabulary in bind (the robot is not in the spec yet)
        for side in SIDES:
            for k in range(c.grasp_vertices):
                eq = spec.add_equality()
                eq.name = f"{side}_grasp_{k}"
                eq.type = mujoco.mjtEq.mjEQ_CONNECT
                eq.objtype = mujoco.mjtObj.mjOBJ_BODY
                eq.name1 = f"{TOWEL}_0"
                eq.active = False
                eq.solref = [0.01, 1.0]

    def bind(self, model: mujoco.MjModel, embodiment: Embodiment) -> None:
        c = self.config
        self._emb = embodiment
        flex = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, TOWEL)
        adr, num = int(model.flex_vertadr[flex]), int(model.flex_vertnum[flex])
        self._vert = slice(adr, adr + num)
        self._vert_body = model.flex_vertbodyid[adr : adr + num].copy()
        n = c.resolution
        if num != n * n:
            raise RuntimeError(f"towel flex has {num} vertices, expected {n * n} ({n} x {n})")
        bodies = [model.body(f"{TOWEL}_{i}") for i in range(num)]
        self._vert_qadr = np.array([model.jnt_qposadr[b.jntadr[0]] for b in bodies])
        self._vert_dofadr = np.array([model.jnt_dofadr[b.jntadr[0]] for b in bodies])
        self._body_rest = model.body_pos[self._vert_body].copy()
        # towel-frame coordinates of every vertex (i = ix * n + iy): the grid centred on the origin
        grid = np.linspace(-c.towel_size_m / 2, c.towel_size_m / 2, n)
        ix, iy = np.divmod(np.arange(num), n)
        self._local = np.column_stack([grid[ix], grid[iy]])
        self._rest_z = c.vertex_radius_m
        self._ideal = ideal_layout(self._local, c.fold_type, c.towel_size_m, n)
        self._flat_error = self._mean_error(self._local, np.zeros(num))
        self._corners = np.array(
            [self._index(0, 0), self._index(n - 1, 0), self._index(n - 1, n - 1), self._index(0, n - 1)]
        )
        lo, hi = (n - 1) // 2, n // 2
        self._mids = [
            (self._index(lo, 0), self._index(hi, 0)),
            (self._index(n - 1, lo), self._index(n - 1, hi)),
            (self._index(lo, n - 1), self._index(hi, n - 1)),
            (self._index(0, lo), self._index(0, hi)),
        ]
        self._steps = fold_steps(c.fold_type, c.towel_size_m, n)
        edges = model.flex_edge[
            model.flex_edgeadr[flex] : model.flex_edgeadr[flex] + model.flex_edgenum[flex]
        ]
        self._edges = edges - adr
        self._edge_rest = np.linalg.norm(
            self._local[self._edges[:, 0]] - self._local[self._edges[:, 1]], axis=1
        )
        # the grippers (parallel jaws) from the embodiment's vocabulary: the body a grasp ties to, the
        # opening, and the pinch zone in the gripper body frame (the finger boxes' extent plus the vertex
        # radius, and one more radius beyond the fingertips)
        self._grippers = {s: self._parallel_gripper(embodiment, s) for s in SIDES}
        self._grip_body = {s: self._grippers[s].body for s in SIDES}
        zone = self._grippers["left"].pinch_zone
        r = c.vertex_radius_m
        self._zone_x = (zone.x_min_m - r, zone.x_max_m + 2 * r)
        self._zone_z = float(zone.half_height_m + r)
        self._slots = {
            s: np.array([model.equality(f"{s}_grasp_{k}").id for k in range(c.grasp_vertices)]) for s in SIDES
        }
        for s in SIDES:
            model.eq_obj2id[self._slots[s]] = self._grip_body[s]
        self._all_slots = np.concatenate([self._slots[s] for s in SIDES])
        self._default_eq = (model.eq_obj1id[self._all_slots].copy(), model.eq_data[self._all_slots].copy())
        self._lut = geom_lut(
            model, {_LEFT: embodiment.effector_geoms("left"), _RIGHT: embodiment.effector_geoms("right")}
        )
        self._control_dt = 1.0 / c.control_hz
        self._speed_window = max(1, round(c.desync_window_s * c.control_hz))
        self._model = model
        self._frame = (np.zeros(2), float(BASE_YAW[c.fold_type]))
        self._reset_episode_state()

    def _index(self, ix: int, iy: int) -> int:
        return ix * self.config.resolution + iy

    def _parallel_gripper(self, embodiment: Embodiment, side: str) -> ParallelGripper:
        grip = embodiment.gripper(side)
        if not isinstance(grip, ParallelGripper):
            raise ValueError(f"{self.name} needs a parallel gripper on the {side} effector, got {grip!r}")
        return grip

    # ----- episode -----
    def _reset_episode_state(self) -> None:
        self._step_count = 0
        self._fold_step = 0
        self._held: dict[str, list[int]] = {s: [] for s in SIDES}
        self._prev_opening = {s: 1.0 for s in SIDES}
        self._hand_phase = {s: 0 for s in SIDES}
        self._grasp_from: dict[str, list[list[float]]] = {s: [] for s in SIDES}
        self._events: dict[str, dict[str, int]] = {s: {} for s in SIDES}
        self._max_strain = 0.0
        #: the two tools' positions over the last ``_speed_window`` control steps (oldest first)
        self._tool_history: list[list[list[float]]] = []
        #: consecutive control steps of the hands' speed ratio out of bounds while both hold cloth
        self._desync_steps = 0

    def initialize_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator
    ) -> None:
        c = self.config
        cx, cy, dyaw = sample_planar_pose(rng, c.center_x_range_m, c.center_y_range_m, c.yaw_range_rad)
        yaw = BASE_YAW[c.fold_type] + dyaw
        self._frame = (np.array([cx, cy]), float(yaw))
        self.place_cloth(data, self.to_world(self._local))
        model.eq_obj1id[self._all_slots] = self._default_eq[0]
        model.eq_data[self._all_slots] = self._default_eq[1]
        data.eq_active[self._all_slots] = 0
        self._reset_episode_state()
        # a gripper that starts closed must open and close again before it can grasp
        self._prev_opening = {s: self._opening(data, s) for s in SIDES}

    def place_cloth(self, data: mujoco.MjData, xy: np.ndarray, z: np.ndarray | float | None = None) -> None:
        """Put every vertex at world ``xy`` (N, 2), height ``z`` (default: resting on the table), at rest."""
        height = np.broadcast_to(self._rest_z if z is None else z, (len(xy),))
        target = np.column_stack([xy, height])
        for k in range(3):
            data.qpos[self._vert_qadr + k] = target[:, k] - self._body_rest[:, k]
            data.qvel[self._vert_dofadr + k] = 0.0

    def ideal_folded_xy(self) -> np.ndarray:
        """World xy (N, 2) of every vertex in the ideal folded layout at this episode's towel pose."""
        return self.to_world(self._ideal)

    def to_world(self, local: np.ndarray) -> np.ndarray:
        """Towel-frame points (N, 2) -> world xy under this episode's initial towel pose."""
        centre, yaw = self._frame
        return local @ rot_z(yaw)[:2, :2].T + centre

    # ----- cloth accessors -----
    def vertex_positions(self, data: mujoco.MjData) -> np.ndarray:
        """World positions (N, 3) of the towel's vertices."""
        return data.flexvert_xpos[self._vert]

    @property
    def local_coords(self) -> np.ndarray:
        """Towel-frame (u, v) rest coordinates of every vertex (N, 2)."""
        return self._local

    def grasp_points(self, step: int | None = None) -> dict[str, int]:
        """The vertex each hand should grasp in fold step ``step`` (default: the current one)."""
        c, n = self.config, self.config.resolution
        step = self._fold_step if step is None else step
        if c.fold_type == "triangle":
            k = max(1, round(c.triangle_grasp_fraction * (n - 1)))
            return {"left": self._index(0, n - 1 - k), "right": self._index(k, n - 1)}
        if step == 0:
            return {"left": self._index(0, n - 1), "right": self._index(n - 1, n - 1)}
        # quarter, second step: the ends of the first fold's crease
        row = round((self._steps[0][1] + c.towel_size_m / 2) / (c.towel_size_m / (n - 1)))
        return {"left": self._index(0, row), "right": self._index(n - 1, row)}

    def target_of(self, vertex: int, step: int | None = None) -> np.ndarray:
        """World xy where ``vertex`` should land at the end of fold step ``step`` (initial towel pose)."""
        step = self._fold_step if step is None else step
        return self.to_world(self._ideal_after(vertex, step))

    def cloth_point(self, data: mujoco.MjData, local: np.ndarray) -> np.ndarray:
        """Where the cloth point with towel-frame rest coordinates ``local`` (2,) is now (bilinear)."""
        n, size = self.config.resolution, self.config.towel_size_m
        f = np.clip((np.asarray(local) + size / 2) / (size / (n - 1)), 0.0, n - 1.0)
        i0 = np.minimum(np.floor(f).astype(int), n - 2)
        w = f - i0
        v = self.vertex_positions(data)
        out = np.zeros(3)
        for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
            weight = (w[0] if dx else 1 - w[0]) * (w[1] if dy else 1 - w[1])
            out += weight * v[self._index(i0[0] + dx, i0[1] + dy)]
        return out

    def landing_point(self, data: mujoco.MjData, vertex: int, step: int | None = None) -> np.ndarray:
        """Current position of the cloth that ``vertex`` should be laid on in fold step ``step``."""
        step = self._fold_step if step is None else step
        return self.cloth_point(data, self._ideal_after(vertex, step))

    def _ideal_after(self, vertex: int, step: int) -> np.ndarray:
        c = self.config
        return ideal_layout(
            self._local[vertex : vertex + 1], c.fold_type, c.towel_size_m, c.resolution, step + 1
        )[0]

    def num_fold_steps(self) -> int:
        return len(self._steps)

    def is_holding(self, side: str) -> bool:
        return bool(self._held[side])

    # ----- grasp model -----
    def _opening(self, data: mujoco.MjData, side: str) -> float:
        return self._grippers[side].opening_m(data)

    def _gripper_frame(self, data: mujoco.MjData, side: str) -> tuple[np.ndarray, np.ndarray]:
        b = self._grip_body[side]
        return data.xpos[b].copy(), data.xmat[b].reshape(3, 3).copy()

    def pinch_candidates(self, data: mujoco.MjData, side: str, opening: float) -> np.ndarray:
        """Vertices between ``side``'s fingertips at finger slide ``opening``, nearest the midline first."""
        pos, mat = self._gripper_frame(data, side)
        local = (self.vertex_positions(data) - pos) @ mat
        inside = (
            (local[:, 0] >= self._zone_x[0])
            & (local[:, 0] <= self._zone_x[1])
            & (np.abs(local[:, 1]) < opening)
            & (np.abs(local[:, 2]) <= self._zone_z)
        )
        idx = np.flatnonzero(inside)
        return idx[np.argsort(np.abs(local[idx, 1]) + np.abs(local[idx, 2]), kind="stable")]

    def _engage(self, model: mujoco.MjModel, data: mujoco.MjData, side: str, vertices: np.ndarray) -> None:
        pos, mat = self._gripper_frame(data, side)
        verts = self.vertex_positions(data)
        for slot, v in zip(self._slots[side], vertices[: self.config.grasp_vertices], strict=False):
            model.eq_obj1id[slot] = self._vert_body[v]
            model.eq_data[slot, 0:3] = 0.0  # anchor on the vertex body: the vertex itself
            model.eq_data[slot, 3:6] = mat.T @ (verts[v] - pos)  # ... held where it is now, gripper frame
            data.eq_active[slot] = 1
            self._held[side].append(int(v))

    def _release(self, data: mujoco.MjData, side: str) -> None:
        data.eq_active[self._slots[side]] = 0
        self._held[side] = []

    def _slip_distance(self, model: mujoco.MjModel, data: mujoco.MjData, side: str) -> float:
        pos, mat = self._gripper_frame(data, side)
        verts = self.vertex_positions(data)
        worst = 0.0
        for slot, v in zip(self._slots[side], self._held[side], strict=False):
            anchor = pos + mat @ model.eq_data[slot, 3:6]
            worst = max(worst, float(np.linalg.norm(verts[v] - anchor)))
        return worst

    def after_step(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        c = self.config
        self._step_count += 1
        verts = self.vertex_positions(data)
        released: list[str] = []
        for side in SIDES:
            opening = self._opening(data, side)
            if self._held[side]:
                slipped = self._slip_distance(model, data, side) > c.slip_distance_m
                if opening > c.release_opening_m or slipped:
                    height = max(verts[v, 2] for v in self._held[side]) - self._rest_z
                    if slipped or height > c.slip_height_m:
                        self.tag_failure("grasp_slip")
                    self._release(data, side)
                    released.append(side)
            elif opening < c.pinch_opening_m <= self._prev_opening[side]:
                cand = self.pinch_candidates(data, side, c.pinch_opening_m)
                if len(cand):
                    self._engage(model, data, side, cand)
                    self._grasp_from[side] = [verts[v, :2].tolist() for v in self._held[side]]
                    self._events[side].setdefault("grasp", self._step_count)
            self._prev_opening[side] = opening
        self._update_phases(data, released)
        self._check_speed_ratio(data)
        strain = (
            np.linalg.norm(verts[self._edges[:, 0]] - verts[self._edges[:, 1]], axis=1) / self._edge_rest
            - 1.0
        )
        self._max_strain = max(self._max_strain, float(strain.max()))
        if self._max_strain > c.max_strain:
            self.tag_failure("overshoot")
        if touching(contact_codes(data, self._lut), _LEFT, _RIGHT):
            self.tag_failure("contact_collision")

    def _update_phases(self, data: mujoco.MjData, released: list[str]) -> None:
        c = self.config
        verts = self.vertex_positions(data)
        for side in SIDES:
            phase = self._hand_phase[side]
            if side in released:
                if phase >= 3:
                    self._hand_phase[side] = 4
                    self._events[side].setdefault("release", self._step_count)
                continue
            held = self._held[side]
            if not held:
                continue
            phase = max(phase, 1)
            if max(verts[v, 2] for v in held) - self._rest_z > c.lift_height_m:
                phase = max(phase, 2)
            for v, start in zip(held, self._grasp_from[side], strict=False):
                target = self.target_of(v)
                carry = target - np.asarray(start)
                span = float(np.linalg.norm(carry))
                if span < 0.02:  # a vertex on the fold line: nowhere to carry it
                    continue
                here = verts[v, :2] - target
                if phase >= 2 and np.linalg.norm(here) < 0.5 * span:
                    phase = max(phase, 3)
                # how far the vertex went beyond its target, along the direction it was carried
                if float(np.dot(here, carry / span)) > c.overshoot_m:
                    self.tag_failure("overshoot")
            self._hand_phase[side] = phase
        both = [s for s in SIDES if self._held[s]]
        if len(both) == 2:
            heights = [max(verts[v, 2] for v in self._held[s]) for s in SIDES]
            if abs(heights[0] - heights[1]) > c.desync_height_m:
                self.tag_failure("temporal_desync")
        for event in ("grasp", "release"):
            t0, t1 = (self._events[s].get(event) for s in SIDES)
            if t0 is not None and t1 is not None and abs(t0 - t1) * self._control_dt > c.desync_s:
                self.tag_failure("temporal_desync")
        if all(self._hand_phase[s] == 4 for s in SIDES) and self._fold_step + 1 < len(self._steps):
            self._fold_step += 1
            self._hand_phase = {s: 0 for s in SIDES}
            self._events = {s: {} for s in SIDES}

    def hand_speeds(self) -> tuple[float, float] | None:
        """The left and right tools' speeds (m/s) over the last ``desync_window_s``; None until that much of
        the episode has run."""
        if len(self._tool_history) <= self._speed_window:
            return None
        first, last = np.array(self._tool_history[0]), np.array(self._tool_history[-1])
        v = np.linalg.norm(last - first, axis=1) / (self._speed_window * self._control_dt)
        return float(v[0]), float(v[1])

    def _check_speed_ratio(self, data: mujoco.MjData) -> None:
        # Two hands carrying one cloth must move together: one hand sweeping the cloth while the other
        # stands still (or crawls) drags the towel out of its fold instead of folding it. The scripted
        # expert's two hands keep a speed ratio under 1.1 whenever either moves faster than 5 cm/s.
        c = self.config
        self._tool_history.append([self._emb.effector_pose(data, s)[0].tolist() for s in SIDES])
        del self._tool_history[: -(self._speed_window + 1)]
        speeds = self.hand_speeds()
        out_of_step = False
        if speeds is not None and all(self._held[s] for s in SIDES):
            fast, slow = max(speeds), min(speeds)
            out_of_step = fast > c.desync_min_speed_mps and fast > c.desync_speed_ratio * slow
        self._desync_steps = self._desync_steps + 1 if out_of_step else 0
        if self._desync_steps * self._control_dt > c.desync_ratio_s:
            self.tag_failure("temporal_desync")

    # ----- observations -----
    @property
    def environment_state_names(self) -> list[str]:
        names = []
        for point in (
            "corner_nl",
            "corner_nr",
            "corner_fr",
            "corner_fl",
            "edge_near",
            "edge_right",
            "edge_far",
            "edge_left",
            "left_tool",
            "right_tool",
        ):
            names += [f"{point}_{a}" for a in "xyz"]
        return [*names, "left_grasp", "right_grasp"]

    def environment_state(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        v = self.vertex_positions(data)
        parts = [v[self._corners].ravel()]
        parts += [0.5 * (v[a] + v[b]) for a, b in self._mids]
        parts += [self._emb.effector_pose(data, s)[0] for s in SIDES]
        parts.append([float(bool(self._held[s])) for s in SIDES])
        return np.concatenate(parts).astype(np.float32)

    # ----- metrics -----
    def _mean_error(self, xy: np.ndarray, dz: np.ndarray) -> float:
        return float(self._errors(xy, dz).mean())

    def _errors(self, xy: np.ndarray, dz: np.ndarray) -> np.ndarray:
        rot, t = rigid_align_2d(self._ideal, xy)
        d = self._ideal @ rot.T + t - xy
        return np.sqrt(np.sum(d * d, axis=1) + dz * dz)

    def fold_quality(self, data: mujoco.MjData) -> dict[str, float]:
        """fold_score, mate_distance_m, corner_error_m, covered_area_ratio (see the module docstring)."""
        v = self.vertex_positions(data)
        err = self._errors(v[:, :2], v[:, 2] - self._rest_z)
        keys = sorted({*self.grasp_points(0).values(), *self.grasp_points(len(self._steps) - 1).values()})
        mean = float(err.mean())
        return {
            "fold_score": float(np.clip(1.0 - mean / self._flat_error, 0.0, 1.0)),
            "mate_distance_m": mean,
            "corner_error_m": float(err[keys].mean()),
            "covered_area_ratio": hull_area(v[:, :2]) / self.config.towel_size_m**2,
        }

    def phase(self) -> int:
        """Lower of the two hands' phases in the current fold step, plus 5 per completed step."""
        return 5 * self._fold_step + min(self._hand_phase.values())

    def released(self, data: mujoco.MjData) -> bool:
        """No grasp held and both grippers open."""
        return not any(self._held.values()) and all(
            self._opening(data, s) >= self.config.release_opening_m for s in SIDES
        )

    def reward_terms(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, float]:
        return self._reward_terms(self.fold_quality(data))

    def _reward_terms(self, q: dict[str, float]) -> dict[str, float]:
        done_steps = self._fold_step
        hp = min(self._hand_phase.values())
        terms = {p: float(done_steps > 0 or hp >= i) for i, p in enumerate(PHASES) if i > 0}
        terms["fold_score"] = q["fold_score"]
        return terms

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        return self._metrics(data, self.fold_quality(data))

    def step_result(self, model: mujoco.MjModel, data: mujoco.MjData) -> StepResult:
        # the fold quality (a Procrustes fit and a convex hull) feeds both the metrics and the reward
        q = self.fold_quality(data)
        return StepResult(self._metrics(data, q), self._reward_terms(q), self.failure_tags(model, data))

    def _metrics(self, data: mujoco.MjData, q: dict[str, float]) -> dict[str, Any]:
        return {
            "success": bool(q["fold_score"] >= self.config.success_score and self.released(data)),
            **q,
            "phase": self.phase(),
            "fold_step": self._fold_step,
            "grasped_vertices": sum(len(h) for h in self._held.values()),
            "max_strain": self._max_strain,
        }


    # ----- save / restore -----
    def get_state(self) -> dict[str, Any]:
        s = self._all_slots
        return {
            **super().get_state(),
            "step_count": self._step_count,
            "fold_step": self._fold_step,
            "held": {k: list(v) for k, v in self._held.items()},
            "prev_opening": dict(self._prev_opening),
            "hand_phase": dict(self._hand_phase),
            "grasp_from": {k: list(v) for k, v in self._grasp_from.items()},
            "events": {k: dict(v) for k, v in self._events.items()},
            "max_strain": self._max_strain,
            "tool_history": [[list(p) for p in row] for row in self._tool_history],
            "desync_steps": self._desync_steps,
            "frame": (self._frame[0].tolist(), self._frame[1]),
            "eq_obj1id": self._model.eq_obj1id[s].tolist(),
            "eq_data": self._model.eq_data[s].tolist(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        s = self._all_slots
        self._step_count = int(state["step_count"])
        self._fold_step = int(state["fold_step"])
        self._held = {k: [int(x) for x in v] for k, v in state["held"].items()}
        self._prev_opening = {k: float(v) for k, v in state["prev_opening"].items()}
        self._hand_phase = {k: int(v) for k, v in state["hand_phase"].items()}
        self._grasp_from = {k: [list(map(float, x)) for x in v] for k, v in state["grasp_from"].items()}
        self._events = {k: {e: int(t) for e, t in v.items()} for k, v in state["events"].items()}
        self._max_strain = float(state["max_strain"])
        self._tool_history = [[list(map(float, p)) for p in row] for row in state["tool_history"]]
        self._desync_steps = int(state["desync_steps"])
        super().set_state(state)
        self._frame = (np.array(state["frame"][0]), float(state["frame"][1]))
        self._model.eq_obj1id[s] = state["eq_obj1id"]
        self._model.eq_data[s] = state["eq_data"]
