"""Privileged model-based teacher for the parkour task: planned footholds walked by the ZMP controller.

The teacher sees the true course (``task.course``: its blocks and height grid), plans the whole crossing at
reset, and walks the plan with the walking controller of ``sim_tasks.experts.locomotion`` (ZMP preview,
balance feedback, inverse-dynamics feed-forward), extended here with per-step foot heights, per-step timing
and swing paths.

1. **Foothold selection** (``plan_footholds``): a shortest path over a 1 cm lattice of sole positions along
   the course, feet alternating (left first), the state being (position, side, length of the last step):
   the last step's length says how far the next swing foot travels, which the cost weighs. A sole position
   is a candidate when the sole rectangle, grown by ``margin_m``, lies wholly on one top that is not a hole
   (the blocks' exact edges; Course.is_hole in effect) and its centre is not near a grid edge
   (``Course.edge_distance`` under 0.1 m costs ``edge_cost``). The feet go ``step_width_m`` / 2 either side
   of a centre line: y = 0, over stepping stones a line through the stones' centres, kept on each stone
   (``centre_line``). A step is allowed up to ``max_step_m`` long (less by ``step_per_rise`` per metre of
   height change), ``max_rise_m`` up, ``max_drop_m`` down, its swing up to ``max_swing_m``, the feet
   ``min_width_m``..``max_width_m`` apart sideways; it costs 1 + ``length_cost`` (length - ``stride_m``)+^2
   + ``swing_cost`` (swing - ``swing_m``)+^2 + ``rise_cost`` abs(rise). So the plan walks normally on flat
   ground, steps one tread at a time with both feet on stairs and boxes (short swings), and takes a long
   step only over a gap. It ends with the feet together on the end pad; PlanError when there is no way.
2. **Timing** (``step_durations``): ``step_s`` a step on flat ground; longer for long swings, height
   changes and steps far from the stance foot (up to ``max_step_s``), with a longer double support.
3. **Swing paths with clearance**: a flat step keeps the controller's 7 cm arc; a step over or onto other
   heights lifts the foot to ``clearance_m`` above the highest top under its swept footprint, moves it and
   lowers it, with the largest overlap of the three phases that keeps half the clearance over the exact
   edges (``SWING_PROFILES``).
4. **Heights**: the feet targets carry the footholds' heights; the pelvis follows the footholds' height
   profile under the planned centre of mass, inside the legs' reach of the stance foot and the next
   foothold (``leg_reach_m``, ``leg_fold_m``), at up to ``walking.height_rate_mps``.
5. **Plan frame**: the controller moves the feet relative to each other, so landing errors (slips, mostly in
   yaw) shift the walk; the footholds still to come are given in the controller's frame, whose pose in the
   world follows the measured stance foot at every step start (``drift_gain``), and a pelvis yaw feedback
   through the stance hips (``yaw_kp``, ``yaw_kd``) keeps the body from turning on its stance foot.
6. **Drop landings**: a step down of ``drop_min_m`` or more (boxes from d = 0.25) is deeper than the legs
   reach from the top it leaves: with the hip over the stance ankle, the ankle's 0.9 rad of dorsiflexion
   (the MJCF's range) keeps the hip-ankle distance above ~0.54 m, so the landing sole stays ~0.1 m short
   of the ground at the planned touchdown (measured: 0.11 m under a 1.17 m pelvis on 0.38 m boxes, and the
   weight then moved onto a foot in the air, which slid sideways: 0 of 50 crossed). The swing's last tick
   is held until the landing sole is within ``touch_m`` of its top (at most ``drop_hold_s``), the pelvis
   going down at ``drop_rate_mps``; it goes on at that rate after the hold down to the height the
   landing leg reaches; and the trailing foot, still on the top, lifts its heel about its toe
   (``heel_lift_rad``) over the hold and the next double support, so its ankle does not jam the body up
   and back while the weight moves forward onto the landing foot.

**Labels off its own plan** (``labels_any_state``, for DAgger): the label of a state is the plan's joint
targets at that tick plus feedback from the state itself (the measured CoM about the measured stance foot
moves the ZMP, the pelvis tilt, yaw and gyro go back through the stance hips, and the plan frame follows the
measured stance foot at every step start), so states near the plan that a learner reaches get corrective
labels. Measured on stairs (d = 0.2, one staircase), on the first treads: executed joint targets with
0.05 rad of noise for 1 s, then frozen for 0.2 s: the teacher recovers and crosses (the test; seeds 0-2 with
the noise alone). 0.1 rad of noise or a 0.5 s freeze there (seed 0), or a 0.15 m/s sideways push (seeds 1
and 2 of 0-2), make it fall about 2 s later: the feet follow the planned pelvis, and nothing re-plans the
remaining footholds sideways.

No flight phase: a gap is crossed by a long step, so a gap wider than ``max_step_m`` minus the sole and its
margins (0.58 m, d = 0.4) has no plan; the expert then stands (``plan_error`` says why).

Randomness: none (the course and the command come from the task).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, replace

import numpy as np

from sim_tasks.embodiments.h1_2 import FOOT_HALF, SIDES, leg_ik
from sim_tasks.env import BimanualEnv
from sim_tasks.experts.base import Expert, min_jerk
from sim_tasks.experts.locomotion import WalkingController, WalkingParams
from sim_tasks.geometry import rot_y, wrap_angle, yaw_of
from sim_tasks.terrain import Course


def _min_jerk(s: np.ndarray) -> np.ndarray:
    """``min_jerk`` on an array."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


#: lift-swing profiles (up, m0, m1, down), gentlest first: rise over [0, up], move over [m0, m1], lower
#: over [down, 1] of the swing phase
SWING_PROFILES = (
    (0.5, 0.0, 1.0, 0.5),
    (0.4, 0.05, 0.95, 0.6),
    (0.35, 0.1, 0.9, 0.65),
    (0.3, 0.15, 0.85, 0.7),
    (0.3, 0.22, 0.78, 0.7),
    (0.3, 0.3, 0.7, 0.7),
)


def _block_columns(course: Course) -> tuple[np.ndarray, ...]:
    """The course blocks' x0, x1, y0, y1, top_z and is_hole, each a column (n_blocks, 1) that broadcasts
    against a row of rectangles."""
    b = course.blocks
    bounds = np.array([(k.x0, k.x1, k.y0, k.y1, k.top_z) for k in b], dtype=float).reshape(-1, 5)
    return (*bounds.T[:, :, None], np.array([k.is_hole for k in b], dtype=bool)[:, None])


def _highest(course: Course, x0: np.ndarray, x1: np.ndarray, y0: np.ndarray, y1: np.ndarray) -> np.ndarray:
    """Per rectangle, the highest top of the blocks it overlaps (the exact edges, not the grid's)."""
    bx0, bx1, by0, by1, bz, _ = _block_columns(course)
    overlap = (bx0 < x1) & (x0 < bx1) & (by0 < y1) & (y0 < by1)
    return np.where(overlap, bz, -np.inf).max(axis=0)


class PlanError(RuntimeError):
    """The foothold search found no way across the course."""


@dataclass(frozen=True)
class ParkourPlanParams:
    """Foothold search, timing, swing and feedback settings of the parkour teacher (m, s, rad)."""

    # --- foothold search (``plan_footholds``)
    lattice_m: float = 0.01
    #: sole rectangle grown by this much (x, y) for a foothold to count as on one top
    margin_m: tuple[float, float] = (0.025, 0.02)
    #: nominal step length (stance foot to the next foothold, along x) and the longest step
    stride_m: float = 0.25
    max_step_m: float = 0.85
    #: the longest step shortens by this much per metre of height change
    step_per_rise: float = 0.8
    max_rise_m: float = 0.45
    max_drop_m: float = 0.45
    step_width_m: float = 0.2
    min_width_m: float = 0.13
    max_width_m: float = 0.75
    length_cost: float = 30.0
    #: how far a swing foot travels (from the foothold it leaves to the next), nominal and at most
    swing_m: float = 0.45
    max_swing_m: float = 1.1
    swing_cost: float = 100.0
    length_bucket_m: float = 0.025
    rise_cost: float = 3.0
    edge_cost: float = 0.5
    #: the last two footholds, feet together, at least this far past the end pad's start
    end_margin_m: float = 0.3
    # --- timing (``step_durations``)
    step_s: float = 0.55
    double_support_s: float = 0.12
    max_step_s: float = 1.6
    #: extra seconds per metre of swing beyond two strides, of height change, of a wider-than-normal weight
    #: transfer, and of distance from the stance foot beyond a stride and a step width
    s_per_m: float = 0.7
    s_per_rise_m: float = 4.0
    s_per_lateral_m: float = 0.0
    s_per_reach_m: float = 5.0
    # --- swing
    clearance_m: float = 0.06
    # --- plan frame (share of the measured stance-foot error taken per step, largest shift and turn)
    drift_gain: float = 0.5
    max_correction_m: float = 0.04
    max_turn_rad: float = 0.08
    # --- feedback
    #: pelvis yaw feedback through the stance hips' yaw joints (N m / rad, N m s / rad)
    yaw_kp: float = 300.0
    yaw_kd: float = 20.0
    #: limit (m) of the walking controller's capture-point step adjustment (``walking.step_gain``)
    max_adjust_m: float = 0.05
    # --- pelvis height: the legs' reach (hip to ankle) kept between these, at up to walking.height_rate_mps
    leg_reach_m: float = 0.83
    leg_fold_m: float = 0.5
    # --- drop landing: a step down of at least ``drop_min_m`` ends its swing only when the sole touches;
    # until then (at most ``drop_hold_s``) the gait holds at the swing's last tick and the pelvis goes down at
    # ``drop_rate_mps``; touching: the sole within ``touch_m`` of its top. The held tick's targets are those
    # of the double support that follows, so the ZMP may already move towards the landing foot and the CoM
    # keeps going forward over the edge (held one tick earlier, in single support: 0 of 10 crossed)
    drop_min_m: float = 0.35
    drop_hold_s: float = 0.5
    drop_rate_mps: float = 0.3
    touch_m: float = 0.04
    #: the trailing foot, left on the top the drop came from, lifts its heel (pitches about its toe) to this
    #: over the next step's double support and back flat over the first ``heel_return`` of its swing: flat,
    #: its ankle would need more than its 0.9 rad of dorsiflexion for the body to come down and forward
    heel_lift_rad: float = 0.55
    heel_return: float = 0.3
    #: the walking controller's own settings (its step adjustment, swing-leg IK, pelvis height rate); the
    #: per-step timing above replaces its fixed step time. The pelvis height changes at up to 0.1 m/s: at
    #: 0.2 m/s the pelvis dropped so fast on a step down that the weight swung past the landing foot and the
    #: robot fell sideways (boxes 0.26-0.32 m: 0/7 seeds at 0.2 m/s, 7/7 at 0.1; stairs at d = 0.4: 2/4 ->
    #: 4/4)
    walking: WalkingParams = WalkingParams(height_rate_mps=0.1)


#: the teacher on courses of long steps over holes (stepping stones, gaps): each double support's foot
#: shares at their own soles (``WalkingParams.shares_at_soles``), the torso turned against the legs
#: (``torso_counter_gain``) and half the pelvis yaw feedback, whose push on the stance sole spun it under
#: long swings (README, "Parkour"; stones d = 0.2: 0% -> 85% on the evaluation seeds); and the soles closer
#: to the edges (margins 5 mm along, 1 cm across), which shortens the step over each hole by ~4 cm: the long
#: steps were where it fell (stones d = 0.3, training seeds 0-19: 2 of 10 -> 20 of 20; along-x margin
#: 0.012 m: 7 of 10, none: 0 of 10, the soles slip off). On gaps (training seeds 0-19) it crosses d = 0.2
#: in 20 of 20 (the defaults: 14) and d = 0.4 in 20 of 20 (the defaults find no plan). Boxes and stairs
#: keep the defaults: the at-soles split breaks the drop landing off boxes (boxes d = 0.3: 92% -> 0%), and
#: this plan crosses stairs at d = 0.4 in 3 of 10 (the defaults: all)
LONG_STEP_PLAN = ParkourPlanParams(
    margin_m=(0.005, 0.01),
    yaw_kp=150.0,
    yaw_kd=10.0,
    walking=WalkingParams(height_rate_mps=0.1, shares_at_soles=True, torso_counter_gain=8.0),
)

#: the terrain types whose courses the teacher crosses with ``LONG_STEP_PLAN``
LONG_STEP_TERRAINS = ("stones", "gaps")
#: on a mixed course, the segment types whose steps take ``LONG_STEP_PLAN``'s margins, yaw gains and walking
#: settings (``ParkourController``'s ``segment_params``); the other segments keep the defaults
LONG_STEP_SEGMENTS = {"gap": LONG_STEP_PLAN, "stones": LONG_STEP_PLAN}
#: the plan fields that a segment's parameters set for its own steps; the rest are the course's
SEGMENT_FIELDS = ("margin_m", "yaw_kp", "yaw_kd", "walking")
#: a step takes a segment's parameters when it lands (or stands) within this of the segment's obstacle (m)
SEGMENT_REACH_M = 0.5


def plan_params_for(terrain: str) -> ParkourPlanParams:
    """The teacher's plan parameters on a course of one terrain type (mixed courses: the defaults, with
    ``segment_params_for``'s per segment)."""
    return LONG_STEP_PLAN if terrain in LONG_STEP_TERRAINS else ParkourPlanParams()


def segment_params_for(terrain: str) -> dict[str, ParkourPlanParams]:
    """Segment type -> the plan parameters of the steps in such segments, on a course of ``terrain``: on
    mixed courses the long-step segments' (``LONG_STEP_SEGMENTS``), else none (one set for the course)."""
    return dict(LONG_STEP_SEGMENTS) if terrain == "mixed" else {}


def _segment_kind_at(course: Course, x: float, reach_m: float) -> str | None:
    """The type of the segment whose obstacle lies within ``reach_m`` of ``x`` (the nearest; flat stretches
    and the pads have none)."""
    best, kind = math.inf, None
    for seg in course.segments:
        if seg.kind in ("start", "end", "flat"):
            continue
        x0, x1 = seg.obstacle_x
        dist = max(x0 - x, 0.0, x - x1)
        if dist <= reach_m and dist < best:
            best, kind = dist, seg.kind
    return kind


@dataclass(frozen=True)
class Foothold:
    """One planned sole placement: centre (x, y), heading, height of the top it stands on, side."""

    x: float
    y: float
    yaw: float
    z: float
    side: str

    def placement(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw, self.z])


def _tops(course: Course, x0: np.ndarray, x1: np.ndarray, y0: np.ndarray, y1: np.ndarray) -> np.ndarray:
    """Per rectangle (x0..x1, y0..y1), the height of the one flat non-hole top holding it wholly, else NaN.

    A rectangle stands on a top when a non-hole block contains it and no higher block overlaps it (a stone
    over a pit: the stone is the top; a rectangle half on a stone and half over the pit has none).
    """
    bx0, bx1, by0, by1, bz, hole = _block_columns(course)
    eps = 1e-9
    inside = (bx0 <= x0 + eps) & (x1 <= bx1 + eps) & (by0 <= y0 + eps) & (y1 <= by1 + eps) & ~hole
    z_in = np.where(inside, bz, -np.inf).max(axis=0)
    z_over = _highest(course, x0, x1, y0, y1)
    ok = np.isfinite(z_in) & (z_over <= z_in + 1e-6)
    return np.where(ok, z_in, np.nan)


def centre_line(
    course: Course, xs: np.ndarray, step_width_m: float = 0.2, margin_m: float = 0.02
) -> np.ndarray:
    """The path's lateral centre at ``xs`` (the feet go ``step_width_m`` / 2 either side of it).

    y = 0 on ground that spans the course's width. Over a run of stepping stones it moves sideways only as
    far as the stones force it: each stone allows the centre within ``room`` of its own centre (where both
    feet fit on it), and the path keeps the previous stone's y while that is allowed, else goes to the
    nearest allowed y (so it shifts by the least the stones need, not from centre to centre); between stones
    it runs straight from one stone's middle to the next, and back to y = 0 a metre past the last. Centre to
    centre, consecutive stones up to 0.6 m apart sideways swung the weight across in one step and past the
    landing foot (d = 0: 0 of 3 evaluation seeds crossed; the least shift: 3 of 3, and 4 of 4 at d = 0.1).
    Keeping the line 5 cm further inside each stone than the feet need made it worse (d = 0.1: 1 of 4).
    """
    yc = np.zeros_like(xs)
    half_foot = FOOT_HALF[1]
    for seg in course.segments:
        if not seg.stones:
            continue
        py, y = [0.0], 0.0
        rooms = []
        for _, _, y0, y1 in seg.stones:
            room = max(0.0, 0.5 * (y1 - y0) - 0.5 * step_width_m - half_foot - margin_m)
            mid = 0.5 * (y0 + y1)
            y = float(np.clip(y, mid - room, mid + room))
            py.append(y)
            rooms.append((mid - room, mid + room))
        py.append(0.0)
        px = [seg.x_range[0]] + [0.5 * (a + b) for a, b, _, _ in seg.stones] + [seg.obstacle_x[1] + 1.0]
        sel = (xs >= px[0]) & (xs <= px[-1])
        yc[sel] = np.interp(xs[sel], px, py)
        for (x0, x1, _, _), (lo, hi) in zip(seg.stones, rooms, strict=True):
            on = (xs >= x0) & (xs <= x1)
            yc[on] = np.clip(yc[on], lo, hi)
    return yc


def plan_footholds(
    course: Course,
    feet0: dict[str, np.ndarray],
    params: ParkourPlanParams | None = None,
    first: str = "left",
    segment_params: dict[str, ParkourPlanParams] | None = None,
) -> list[Foothold]:
    """Footholds from the start stance (``feet0``: side -> sole (x, y)) across ``course`` to its end pad.

    Steps alternate sides, ``first`` swinging first. A shortest path over states (lattice position, side,
    length of the step that put the foot there, in ``length_bucket_m`` buckets): the last step's length tells
    how far the next swing foot travels (it left from that far behind the stance foot), which the cost
    weighs. ``segment_params`` (segment type -> parameters): over such a segment's obstacle, and within
    ``SEGMENT_REACH_M`` of it, the soles keep its ``margin_m`` instead (over the whole segment, its run-up
    included, the 5 mm of ``LONG_STEP_PLAN`` put a landing off a box 1 cm from the box's wall: mixed
    d = 0.2, seed 1,000,007, fell there). Raises PlanError when no sequence of allowed steps reaches the
    end pad.
    """
    p = params or ParkourPlanParams()
    seg_p = segment_params or {}
    hx, hy = FOOT_HALF
    x_start = min(float(feet0[s][0]) for s in SIDES)
    x_goal = course.end_x + p.end_margin_m
    n = int(math.ceil((x_goal + p.max_step_m - x_start) / p.lattice_m)) + 1
    xs = x_start + np.arange(n) * p.lattice_m
    mx, my = np.full(n, p.margin_m[0]), np.full(n, p.margin_m[1])
    for seg in course.segments:
        if seg.kind in seg_p:
            x0, x1 = seg.obstacle_x
            sel = (xs >= x0 - SEGMENT_REACH_M) & (xs <= x1 + SEGMENT_REACH_M)
            mx[sel], my[sel] = seg_p[seg.kind].margin_m
    stones_margin = seg_p["stones"].margin_m[1] if "stones" in seg_p else p.margin_m[1]
    yc = centre_line(course, xs, p.step_width_m, stones_margin)
    half_w = p.step_width_m / 2
    side_y = {"left": yc + half_w, "right": yc - half_w}
    tops = {
        s: _tops(course, xs - hx - mx, xs + hx + mx, side_y[s] - hy - my, side_y[s] + hy + my) for s in SIDES
    }
    near_edge = {s: (course.edge_distance(xs, side_y[s]) < 0.1).astype(float) for s in SIDES}
    k_max = int(round(p.max_step_m / p.lattice_m))
    bq = p.length_bucket_m
    n_b = int(round(p.max_step_m / bq)) + 1
    lengths = np.arange(n_b) * bq  # bucket b: the last step was about b * bq long
    other = {"left": "right", "right": "left"}
    cost = {s: np.full((n, n_b), np.inf) for s in SIDES}
    back_i = {s: np.full((n, n_b), -1, dtype=np.int64) for s in SIDES}
    back_b = {s: np.full((n, n_b), 0, dtype=np.int64) for s in SIDES}

    def relax(x_s: float, y_s: float, z_s: float, c_s: np.ndarray, side_s: str, lo: int, src: int) -> None:
        """Steps from a stance at (x_s, y_s, z_s) whose state costs are ``c_s`` per bucket."""
        land = other[side_s]
        j = np.arange(lo, min(n, lo + k_max))
        z = tops[land][j]
        length = xs[j] - x_s
        ok = np.isfinite(z)
        dz = np.where(ok, z - z_s, 0.0)
        ok &= (dz <= p.max_rise_m) & (-dz <= p.max_drop_m) & (length > 0)
        ok &= length <= p.max_step_m - p.step_per_rise * np.abs(dz)
        width = side_y[land][j] - y_s if land == "left" else y_s - side_y[land][j]
        ok &= (width >= p.min_width_m) & (width <= p.max_width_m)
        if not ok.any():
            return
        j, length, dz = j[ok], length[ok], dz[ok]
        base = 1.0 + p.length_cost * np.maximum(length - p.stride_m, 0.0) ** 2 + p.rise_cost * np.abs(dz)
        base += p.edge_cost * near_edge[land][j]
        live = np.flatnonzero(np.isfinite(c_s))
        swing = lengths[live][:, None] + length[None, :]
        total = c_s[live][:, None] + p.swing_cost * np.maximum(swing - p.swing_m, 0.0) ** 2
        total = np.where(swing <= p.max_swing_m, total, np.inf)
        best = np.argmin(total, axis=0)
        new = total[best, np.arange(len(j))] + base
        b_new = np.minimum(np.rint(length / bq).astype(np.int64), n_b - 1)
        better = new < cost[land][j, b_new]
        jb, bb = j[better], b_new[better]
        cost[land][jb, bb] = new[better]
        back_i[land][jb, bb] = src
        back_b[land][jb, bb] = live[best[better]]

    stance0 = other[first]
    x_s0, y_s0 = float(feet0[stance0][0]), float(feet0[stance0][1])
    start = np.full(n_b, np.inf)
    start[0] = 0.0  # the feet start side by side
    relax(x_s0, y_s0, float(course.height_at(x_s0, y_s0)), start, stance0, 0, -1)
    for i in range(n):
        if xs[i] >= x_goal:
            break
        for s in SIDES:
            if np.isfinite(cost[s][i]).any():
                relax(float(xs[i]), float(side_y[s][i]), float(tops[s][i]), cost[s][i], s, i + 1, i)
    goal = np.flatnonzero(xs >= x_goal)
    best: tuple[float, int, int, str] | None = None
    for s in SIDES:
        sub = cost[s][goal]
        if np.isfinite(sub).any():
            gi, gb = np.unravel_index(np.argmin(sub), sub.shape)
            if best is None or sub[gi, gb] < best[0]:
                best = (float(sub[gi, gb]), int(goal[gi]), int(gb), s)
    if best is None:
        reached = [xs[i] for s in SIDES for i in range(n) if np.isfinite(cost[s][i]).any()]
        raise PlanError(
            f"no foothold sequence crosses the course (the search reaches x = "
            f"{max(reached, default=x_start):.2f} m of {x_goal:.2f} m)"
        )
    _, i, b, s = best
    chain: list[Foothold] = []
    while i >= 0:
        chain.append(Foothold(float(xs[i]), float(side_y[s][i]), 0.0, float(tops[s][i]), s))
        i, b, s = int(back_i[s][i, b]), int(back_b[s][i, b]), other[s]
    chain.reverse()
    # feet together: the other foot steps up beside the last one, if it can stand there
    last = chain[-1]
    side = other[last.side]
    y = last.y + (p.step_width_m if side == "left" else -p.step_width_m)
    mx, my = p.margin_m
    z = _tops(
        course,
        np.array([last.x - hx - mx]),
        np.array([last.x + hx + mx]),
        np.array([y - hy - my]),
        np.array([y + hy + my]),
    )[0]
    if np.isfinite(z):
        chain.append(Foothold(last.x, y, 0.0, float(z), side))
    return chain


def step_durations(
    footholds: list[Foothold], feet0: dict[str, np.ndarray], p: ParkourPlanParams, dt: float
) -> tuple[list[int], list[int]]:
    """Ticks per step and double-support ticks per step: longer for long swings and height changes.

    ``feet0``: side -> start placement (x, y, yaw, z)."""
    pos = {s: (float(feet0[s][0]), float(feet0[s][1]), float(feet0[s][3])) for s in SIDES}
    n_steps, n_ds = [], []
    other = {"left": "right", "right": "left"}
    for f in footholds:
        x0, y0, z0 = pos[f.side]
        swing = math.hypot(f.x - x0, f.y - y0)
        rise = abs(f.z - z0)
        # the double support moves the weight from this swing foot's old place to the stance foot: a wider
        # transfer than a normal step's needs more time (the ZMP can only follow the plan so fast)
        sx, sy, _ = pos[other[f.side]]
        lateral = max(0.0, abs(sy - y0) - p.step_width_m - 0.02)
        extra = p.s_per_lateral_m * lateral
        # the centre of mass travels about the distance from the stance foot to this foothold
        reach = max(0.0, math.hypot(f.x - sx, f.y - sy) - p.stride_m - p.step_width_m)
        t = (
            p.step_s
            + p.s_per_m * max(0.0, swing - 2 * p.stride_m)
            + p.s_per_rise_m * rise
            + extra
            + p.s_per_reach_m * reach
        )
        t = min(p.max_step_s, t)
        ds = p.double_support_s + 0.25 * (t - p.step_s - extra) + extra
        total = max(round(t / dt), round(ds / dt) + 4)
        n_steps.append(total)
        n_ds.append(max(1, round(ds / dt)))
        pos[f.side] = (f.x, f.y, f.z)
    return n_steps, n_ds


class ParkourController(WalkingController):
    """The walking controller walking a fixed foothold plan: per-step heights, timing and swing paths."""

    def __init__(
        self,
        env: BimanualEnv,
        params: WalkingParams | None = None,
        plan_params: ParkourPlanParams | None = None,
        segment_params: dict[str, ParkourPlanParams] | None = None,
    ) -> None:
        """``segment_params``: segment type -> parameters whose ``SEGMENT_FIELDS`` (edge margins, yaw gains,
        walking settings) hold for the footholds over such segments and the steps that land within
        ``SEGMENT_REACH_M`` of their obstacles; everything else is ``plan_params``."""
        self.pp = plan_params or ParkourPlanParams()
        self.segment_params = dict(segment_params or {})
        self._course_pp = self.pp
        super().__init__(env, params or self.pp.walking)
        self._course_p = self.p

    # ----- episode -----
    def reset_plan(self, course: Course) -> None:
        """Reset the gait and plan the crossing of ``course``; PlanError when there is none (the controller
        then stands: an empty plan)."""
        # the course's own parameters: the last episode may have ended on a segment's
        self.pp, self.p = self._course_pp, self._course_p
        self.reset()
        self.course = course
        for s in SIDES:
            x, y, yaw = self.feet0[s]
            self.feet0[s] = np.array([x, y, yaw, float(course.height_at(x, y))])
        self.footholds: list[Foothold] = []
        self._steps, self._ds, self._starts, self._swings = [], [], [0], []
        self.stop_step = -1
        self._drops: set[int] = set()
        self._held = 0
        self._heel_phi = 0.0
        self.frame = np.zeros(3)  # the plan frame's pose in the world (x, y, yaw)
        self._profile_x = np.array([float(self.feet0[s][0]) for s in SIDES])
        self._profile_z = np.array([float(self.feet0[s][3]) for s in SIDES])
        feet_xy = {s: self.feet0[s][:2] for s in SIDES}
        self._step_pp: list[ParkourPlanParams] = []
        self.footholds = plan_footholds(course, feet_xy, self.pp, "left", self.segment_params)
        self._steps, self._ds = step_durations(self.footholds, self.feet0, self.pp, self.dt)
        plan = [f.placement() for f in self.footholds]
        self._drops = {
            j for j in range(1, len(plan)) if plan[j - 1][3] - plan[j][3] >= self.pp.drop_min_m
        }
        self._held = 0
        self._starts = np.concatenate([[0], np.cumsum(self._steps)]).astype(int).tolist()
        self.stop_step = len(self.footholds) - 1
        self._swings = [self._swing_profile(j) for j in range(len(self.footholds))]
        self._step_pp = [self._params_of_step(j) for j in range(len(self.footholds))]
        xz = sorted(
            [(float(self.feet0[s][0]), float(self.feet0[s][3])) for s in SIDES]
            + [(f.x, f.z) for f in self.footholds]
        )
        self._profile_x = np.array([a for a, _ in xz])
        self._profile_z = np.array([b for _, b in xz])

    @property
    def plan_ok(self) -> bool:
        return bool(self.footholds)

    def _params_of_step(self, j: int) -> ParkourPlanParams:
        """Step j's parameters: those of the segment whose obstacle its landing foothold is near (else its
        stance foothold), with only ``SEGMENT_FIELDS`` taken from them; the course's elsewhere."""
        base = self._course_pp
        if not self.segment_params:
            return base
        stance_x = self.footholds[j - 1].x if j > 0 else float(self.feet0["right"][0])
        for x in (self.footholds[j].x, stance_x):
            kind = _segment_kind_at(self.course, x, SEGMENT_REACH_M)
            if kind is not None:
                if kind not in self.segment_params:
                    return base
                seg = self.segment_params[kind]
                return replace(base, **{f: getattr(seg, f) for f in SEGMENT_FIELDS})
        return base

    def _use_step_params(self) -> None:
        """The current step's parameters in effect (``pp`` and the walking controller's ``p``) from its swing
        on: its double support keeps the last step's, so the ground wrench's split (which differs only
        with both feet down, ``WalkingParams.shares_at_soles``) never changes under a double support, and
        the torso gain goes from the last step's to this one's over the swing, so the torso's yaw target does
        not jump."""
        j, i = self.step_of(self.tick)

        def of(q: int) -> ParkourPlanParams:
            return self._step_pp[q] if 0 <= q < len(self._step_pp) else self._course_pp

        n, n_ds = self._ticks(j)
        prev, pp = of(j - 1), of(j)
        if j < 0 or i < n_ds:
            pp = prev
        self.pp = pp
        walking = self._course_p if pp is self._course_pp else pp.walking
        g0, g1 = prev.walking.torso_counter_gain, pp.walking.torso_counter_gain
        if g0 != g1:
            s = (i - n_ds + 1) / max(1, n - n_ds)
            walking = replace(walking, torso_counter_gain=g0 + min(1.0, s) * (g1 - g0))
        self.p = walking

    # ----- timing -----
    def _ticks(self, j: int) -> tuple[int, int]:
        """(ticks, double-support ticks) of step j (steps past the plan: the nominal step)."""
        if 0 <= j < len(self._steps):
            return self._steps[j], self._ds[j]
        return super()._ticks(j)

    def _step_at(self, rel: int) -> tuple[int, int]:
        total = self._starts[-1]
        if rel >= total:
            extra = rel - total
            return len(self._steps) + extra // self.n_step, extra % self.n_step
        j = bisect_right(self._starts, rel) - 1
        return j, rel - self._starts[j]

    # ----- plan -----
    def placements(self, upto: int, cmd: np.ndarray) -> list[np.ndarray]:
        """Committed placements as committed, then the footholds still to come in the plan frame.

        The controller works in its own plan frame: the legs move the feet relative to each other as
        planned, so every landing error (a foot slipping, mostly turning, or landing short) shifts and turns
        the rest of the walk. The footholds are fixed in the world, so the ones still to come are mapped into
        the plan frame, whose pose in the world (``frame``: x, y, yaw) follows the measured stance foot at
        every step start (by ``drift_gain`` of the error, at most ``max_correction_m`` / ``max_turn_rad``).
        """
        j_now, i_now = self.step_of(self.tick)
        if j_now >= 0 and len(self.placed) == j_now and j_now <= self.stop_step and i_now == 0:
            self._update_frame(j_now)
        out = list(self.placed)
        for f in self.footholds[len(out) : upto + 1]:
            out.append(self.to_plan(f.placement()))
        return out

    def to_plan(self, placement: np.ndarray) -> np.ndarray:
        """A world placement (x, y, yaw, z) in the plan frame."""
        tx, ty, th = self.frame
        c, s = math.cos(th), math.sin(th)
        dx, dy = placement[0] - tx, placement[1] - ty
        return np.array([c * dx + s * dy, -s * dx + c * dy, placement[2] - th, placement[3]])

    def to_world(self, xy: np.ndarray) -> np.ndarray:
        """A plan-frame point (x, y) in the world."""
        tx, ty, th = self.frame
        c, s = math.cos(th), math.sin(th)
        return np.array([tx + c * xy[0] - s * xy[1], ty + s * xy[0] + c * xy[1]])

    def _update_frame(self, j: int) -> None:
        """Move the plan frame part of the way to where the measured stance foot of step j says it is."""
        side = "right" if self.swing_side(j) == "left" else "left"
        planned = self.stance_of(j, self.placed)
        pos, mat = self.emb.sole_pose(self.env.data, side)
        tx, ty, th = self.frame
        here = self.to_world(planned[:2])
        err = pos[:2] - here
        err_yaw = wrap_angle(yaw_of(mat) - (planned[2] + th))
        pp = self.pp
        step = np.clip(pp.drift_gain * err, -pp.max_correction_m, pp.max_correction_m)
        th_new = th + float(np.clip(pp.drift_gain * err_yaw, -pp.max_turn_rad, pp.max_turn_rad))
        c, s = math.cos(th_new), math.sin(th_new)
        rotated = np.array([c * planned[0] - s * planned[1], s * planned[0] + c * planned[1]])
        t_new = here + step - rotated
        self.frame = np.array([t_new[0], t_new[1], th_new])

    def _swing_start(self, j: int) -> np.ndarray:
        """Placement (x, y, yaw, z) the swing foot of step j leaves from."""
        side = self.swing_side(j)
        for q in range(j - 1, -1, -1):
            if self.swing_side(q) == side:
                return self.footholds[q].placement()
        return self.feet0[side]

    def _swing_profile(self, j: int) -> tuple:
        """How step j's foot swings: ("arc", apex) over flat ground, else ("lift", apex, up, m0, m1, down): up
        to ``apex`` over the swing phase [0, up], forward over [m0, m1], down onto the foothold over
        [down, 1]; the gentlest of a few profiles that keeps the sole ``clearance_m`` / 2 above the terrain
        under its footprint while it moves forward (the blocks' exact edges) and never below it."""
        a, b = self._swing_start(j), self.footholds[j].placement()
        z0, z1 = float(a[3]), float(b[3])
        hx, hy = FOOT_HALF[0] + 0.01, FOOT_HALF[1] + 0.01
        t = np.linspace(0.0, 1.0, 41)
        px, py = a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])
        under = _highest(self.course, px - hx, px + hx, py - hy, py + hy)
        top = max(z0, z1)
        if float(under.max()) <= top + 0.01 and abs(z1 - z0) < 0.01:
            return ("arc", self.p.swing_height_m)
        apex = float(max(top, under.max())) + self.pp.clearance_m
        s = np.linspace(0.0, 1.0, 61)
        for up, m0, m1, down in SWING_PROFILES:
            x, y, z = self._lift_points(a, b, (apex, up, m0, m1, down), s)
            foot = _highest(self.course, x - hx, x + hx, y - hy, y + hy)
            moving = (s > m0) & (s < m1)
            if np.all(z[moving] >= foot[moving] + 0.5 * self.pp.clearance_m) and np.all(z >= foot - 0.005):
                return ("lift", apex, up, m0, m1, down)
        return ("lift", apex, *SWING_PROFILES[-1])

    @staticmethod
    def _lift_points(
        a: np.ndarray, b: np.ndarray, shape: tuple, s: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sole centres (x, y, z) at swing phases ``s`` of a lift swing (``shape``: apex, up, m0, m1, down)
        from placement ``a`` to ``b``."""
        apex, up, m0, m1, down = shape
        s = np.asarray(s, dtype=float)
        z = np.full(s.shape, apex)
        rise, fall = s <= up, s >= down
        z[rise] = a[3] + _min_jerk(s[rise] / up) * (apex - a[3])
        z[fall] = apex + _min_jerk((s[fall] - down) / (1.0 - down)) * (b[3] - apex)
        m = _min_jerk((s - m0) / (m1 - m0))
        return a[0] + m * (b[0] - a[0]), a[1] + m * (b[1] - a[1]), z

    def _feet_targets(
        self, k: int, placed: list[np.ndarray]
    ) -> tuple[dict[str, np.ndarray], str | None, float]:
        """Per foot (x, y, yaw, height above the start sole height), the swinging side and the swing phase."""
        j, i = self.step_of(k)
        feet = self.feet_at_end(placed[: max(j, 0)])
        out = {s: np.array([*feet[s][:3], feet[s][3]]) for s in SIDES}
        if j < 0 or j > self.stop_step or j >= len(placed):
            return out, None, 0.0
        n, n_ds = self._ticks(j)
        if i < n_ds:
            return out, None, 0.0
        side = self.swing_side(j)
        s = (i - n_ds + 1) / (n - n_ds)
        start, land = feet[side], placed[j].copy()
        land[:2] += np.clip(self.adjust, -self.pp.max_adjust_m, self.pp.max_adjust_m)
        shape = self._swings[j]
        yaw = start[2] + min_jerk(s) * wrap_angle(land[2] - start[2])
        if shape[0] == "arc":
            m = min_jerk(s)
            lift = shape[1] * 16.0 * s * s * (1.0 - s) ** 2
            z = start[3] + m * (land[3] - start[3]) + lift
            out[side] = np.array([*(start[:2] + m * (land[:2] - start[:2])), yaw, z])
        else:
            x, y, z = self._lift_points(start, land, shape[1:], np.array([s]))
            out[side] = np.array([x[0], y[0], yaw, z[0]])
        return out, side, s

    # ----- pelvis height -----
    def pelvis_height_goal(self) -> float:
        """Nominal height over the footholds' profile under the planned CoM, inside the legs' reach of the
        stance foot (from the planned CoM) and of the foothold the swing foot goes to (from about where the
        CoM will be at its touchdown: halfway between the feet)."""
        p, pp = self.p, self.pp
        cx = float(self.to_world(np.array([self.cx[0], self.cy[0]]))[0])  # the planned CoM in the world
        goal = p.pelvis_height_m + float(np.interp(cx, self._profile_x, self._profile_z))
        j, _ = self.step_of(self.tick)
        if not 0 <= j < len(self.footholds):
            return goal
        stance = self.stance_of(j, [f.placement() for f in self.footholds])  # world frame
        land = self.footholds[j].placement()
        half_w = 0.5 * self.pp.step_width_m
        reach = [
            (stance[3], stance[0] - 0.03 - cx, 0.0),
            (land[3], 0.5 * (land[0] - stance[0]), max(0.0, 0.5 * abs(land[1] - stance[1]) - half_w)),
        ]
        hi, lo = math.inf, -math.inf
        hip_drop = 0.14 + 0.07  # hip below the pelvis origin, ankle above the sole
        for z, dx, dy in reach:
            h = min(math.hypot(dx, dy), pp.leg_reach_m - 0.05)
            hi = min(hi, float(z) + hip_drop + math.sqrt(pp.leg_reach_m**2 - h * h))
            if h < pp.leg_fold_m:
                lo = max(lo, float(z) + hip_drop + math.sqrt(pp.leg_fold_m**2 - h * h))
        return float(min(max(goal, lo), hi))

    def _heel_angle(self, j: int) -> float:
        """Heel lift of step j's swing foot when step j follows a drop (0 otherwise): up over the drop's hold
        and this step's double support, back flat over the first ``heel_return`` of its swing."""
        if j - 1 not in self._drops:
            return 0.0
        pp = self.pp
        j_now, i = self.step_of(self.tick)
        if j_now == j - 1:  # holding at the drop's touchdown
            return pp.heel_lift_rad * min(1.0, self._held * self.dt / pp.drop_hold_s)
        n, n_ds = self._ticks(j)
        if i < n_ds:  # on from where the hold left it
            return max(self._heel_phi, pp.heel_lift_rad * (i + 1) / n_ds)
        return pp.heel_lift_rad * max(0.0, 1.0 - (i - n_ds + 1) / (pp.heel_return * (n - n_ds)))

    def _lift_heel(self, action: np.ndarray, side: str, phi: float) -> None:
        """Pitch foot ``side`` about its toe by ``phi`` (heel up) in ``action``: the same toe on the planned
        pose, the leg's joint targets moved by the difference of the two IK solutions."""
        pd, emb = self.plan, self.emb
        b = emb.base_qadr
        pelvis = pd.qpos[b : b + 3].copy()
        pmat = pd.xmat[emb.pelvis_body].reshape(3, 3)
        sole = pd.site_xpos[emb.sole_site[side]].copy()
        smat = pd.site_xmat[emb.sole_site[side]].reshape(3, 3)
        toe = sole + smat @ np.array([FOOT_HALF[0], 0.0, 0.0])
        tilted = smat @ rot_y(phi)
        lifted = toe - tilted @ np.array([FOOT_HALF[0], 0.0, 0.0])
        idx = self._leg_idx[side]
        action[idx] += leg_ik(side, pelvis, pmat, lifted, tilted) - leg_ik(side, pelvis, pmat, sole, smat)

    def _drop_hold(self) -> bool:
        """True at the last tick of a drop step's swing while its sole has not touched (for drop_hold_s)."""
        j, i = self.step_of(self.tick)
        if j not in self._drops or i != self._ticks(j)[0] - 1 or j >= len(self.placed):
            self._held = 0
            return False
        if self._held * self.dt >= self.pp.drop_hold_s:
            return False
        sole, _ = self.emb.sole_pose(self.env.data, self.swing_side(j))
        return float(sole[2]) - float(self.footholds[j].z) > self.pp.touch_m

    def act(self, cmd: np.ndarray, walk: bool) -> np.ndarray:
        if self.segment_params:
            self._use_step_params()
        hold = self.t0 is not None and self._drop_hold()
        if self.t0 is not None:
            self.height_goal = self.pelvis_height_goal()
        j, _ = self.step_of(self.tick)
        if hold or (j - 1 in self._drops and self.z_plan > self.height_goal):
            # down at the drop rate (the walking controller's own rate, and this much more): during the hold,
            # and in the step after the drop until the height the landing leg reaches
            extra = (self.pp.drop_rate_mps - self.p.height_rate_mps) * self.dt
            if hold:
                self.height_goal = -math.inf
            else:
                extra = min(extra, self.z_plan - self.height_goal)
            self.z_plan -= extra
        action = super().act(cmd, walk)
        if hold:
            self.tick -= 1  # the same tick again: the swing's end
            self._held += 1
        trailing = j + 1 if hold else j  # the step whose swing foot is the trailing one
        phi = self._heel_angle(trailing) if self.t0 is not None else 0.0
        if phi > 0:
            self._lift_heel(action, self.swing_side(trailing), phi)
        self._heel_phi = phi
        pp = self.pp
        if pp.yaw_kp > 0 or pp.yaw_kd > 0:
            # pelvis yaw feedback through the stance hips' yaw joints (the walking controller has none): the
            # swing leg's reaction otherwise turns the body on its stance foot a few degrees a step
            swing = self.debug["swing"]
            stance = [s for s in SIDES if s != swing]
            planned = yaw_of(self.plan.xmat[self.emb.pelvis_body].reshape(3, 3)) + float(self.frame[2])
            err = wrap_angle(yaw_of(self.emb.base_pose(self.env.data)[1]) - planned)
            wz = float(self.emb.sensor(self.env.data, "imu_gyro")[2])
            tau = (pp.yaw_kp * err + pp.yaw_kd * wz) / len(stance)
            for s in stance:
                i = self._leg_idx[s][0]
                action[i] += tau / self._kp[i]
        return action


class ParkourExpert(Expert):
    """Walks the planned footholds across the parkour course (see the module docstring)."""

    name = "parkour"
    embodiments = ("h1_2",)
    #: every tick feeds back the measured CoM about the measured stance foot, the pelvis tilt, yaw and gyro,
    #: and every step start moves the plan frame towards the measured stance foot, so its label fits a state
    #: near its plan that a learner reaches (tests/sim_tasks/test_parkour.py perturbs a crossing mid-course)
    labels_any_state = True

    def __init__(
        self, env: BimanualEnv, noise_m: float = 0.0, params: ParkourPlanParams | None = None
    ) -> None:
        super().__init__(env, noise_m)
        if noise_m > 0:
            raise ValueError(
                "the humanoid experts take no waypoint noise (--noise must be 0; --action-noise perturbs "
                "the executed joint targets)"
            )
        terrain = env.task.config.terrain
        # explicit parameters hold for the whole course; the teacher's own take per-segment ones on mixed
        segments = segment_params_for(terrain) if params is None else {}
        self.controller = ParkourController(
            env, plan_params=params or plan_params_for(terrain), segment_params=segments
        )

    def reset(self, rng: np.random.Generator) -> None:
        self._steps = 0
        self.plan_error: str | None = None
        try:
            self.controller.reset_plan(self.env.task.course)
        except PlanError as exc:
            self.plan_error = str(exc)

    @property
    def done(self) -> bool:
        return self._steps >= self.env.task.config.episode_steps

    def act(self, obs: dict) -> np.ndarray:
        ctl = self.controller
        # no plan: stand (an empty plan never starts the gait)
        cmd = self.env.task.command(self.env.data) if ctl.plan_ok else np.zeros(3)
        action = ctl.act(cmd, ctl.plan_ok)
        self._steps += 1
        return action.astype(np.float32)


__all__ = [
    "Foothold",
    "ParkourController",
    "ParkourExpert",
    "ParkourPlanParams",
    "PlanError",
    "plan_footholds",
    "plan_params_for",
    "segment_params_for",
    "step_durations",
]
