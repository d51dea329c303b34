"""Scripted whole-body expert for the humanoid tasks: a model-based walking controller.

Nothing holds the robot up: it acts only through the 27 joint targets of the ``h1_2`` action. The pieces:

1. **Footstep plan** from the velocity command: fixed step time (``step_s``, of which ``double_support_s``
   in double support), each step displaces the stance by (vx, vy) * step time in the heading frame and
   turns it by yaw rate * step time, feet ``step_width_m`` apart. Steps not yet started are re-planned
   every tick from the current command; a zero command ends the walk with a feet-together step.
2. **Centre-of-mass plan**: ZMP preview control on the linear inverted pendulum (Kajita et al. 2003),
   1.6 s of preview over the ZMP reference that the footsteps define (stance-foot centre in single
   support, linear transfer in double support).
3. **Whole-body kinematics**: pelvis upright at 0.96 m, its xy shifted until the model's whole-body CoM
   (arms and any payload included) sits on the planned CoM; closed-form leg IK for the feet (swing foot
   on a 7 cm min-jerk arc); the arm joints come from the task layer (below) and enter the planned pose,
   so a reaching arm or a carried payload moves the pelvis to keep the whole-body CoM on the plan.
4. **Balance feedback** (ankle strategy): the measured CoM position and velocity error relative to the
   stance foot (measured CoM about the measured foot, turned by the foot's yaw slip into the plan's frame,
   against the planned CoM about the planned foot, so that drift from the plan is no error) moves the
   commanded ZMP (``zmp_gain_pos`` / ``zmp_gain_vel``), clamped to the support
   area; the same error also nudges the swing foot's landing point (``step_gain``), as a capture-point
   step adjustment.
5. **Joint torques through the PD targets**: feed-forward torques are gravity (recursive Newton-Euler on
   the planned pose) minus the Jacobian-transpose of the foot force at the commanded ZMP (split between
   the feet in double support) plus the payload's weight on the palms (mass from the task config), and
   the actuators' damping on the planned joint velocity; each is sent as
   ``q_des + (tau_ff + kd qd_des) / kp``, which the position servo turns back into that torque (capped at
   the effort limit).

Task layer: ``WalkExpert`` (arms idle, or tracking the task's hand targets by min-jerk paths and
null-space-regularised arm IK), ``WalkAndReachExpert`` (walk, stop, crouch, reach over the table edge with
the nearer hand), ``CarryExpert`` (support grasp: the box on the upturned palms, fingers curled up in front
of it, thumbs at its sides; nothing attaches it).

Randomness: none beyond the env's (commands, pushes and targets come from the task).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import scipy.linalg

from sim_tasks.embodiments.h1_2 import FOOT_HALF, SIDES, H12Embodiment, leg_ik
from sim_tasks.env import BimanualEnv
from sim_tasks.experts.base import Expert, min_jerk
from sim_tasks.geometry import mean_angle, rot_z, wrap_angle, yaw_of, yaw_quat
from sim_tasks.tasks.locomotion import NOMINAL_HEIGHT_M

GRAVITY = 9.81


@dataclass(frozen=True)
class WalkingParams:
    """Gait timing (s), geometry (m) and feedback gains of the walking controller."""

    step_s: float = 0.5
    double_support_s: float = 0.1
    step_width_m: float = 0.2
    min_step_width_m: float = 0.15
    swing_height_m: float = 0.07
    pelvis_height_m: float = NOMINAL_HEIGHT_M
    crouch_s: float = 1.0
    preview_s: float = 1.6
    #: seconds between deciding to walk and the first step starting (the preview sees the shift coming)
    start_lead_s: float = 0.6
    zmp_gain_pos: float = 1.5
    zmp_gain_vel: float = 0.4
    step_gain: float = 0.0
    #: pelvis roll/pitch feedback through the stance hips (N m / rad, N m s / rad)
    posture_kp: float = 200.0
    posture_kd: float = 15.0
    #: solve the swing leg's IK from the measured pelvis orientation (so a tilted pelvis does not
    #: swing the foot off its path)
    swing_from_measured: bool = False
    #: double support: each foot's share of the ground force at its own sole centre
    #: (``split_ground_wrench``). False, the default every locomotion expert's demos and benchmarks were
    #: made with: each share about the ZMP, an equal and opposite moment on each sole that grows with
    #: the distance between the feet (a long step lands with the front foot's toe turned up)
    shares_at_soles: bool = False
    #: ZMP kept this far inside the sole edges (m)
    zmp_margin_m: float = 0.015
    #: fastest change of the pelvis height after the start crouch (m/s), towards ``height_goal``
    height_rate_mps: float = 0.1
    #: torso yaw against the legs' (rad per m^2): ``gain * sum over feet of y * x`` (each sole in the
    #: pelvis heading frame), so the upper body turns the way a walker's shoulders do, against the
    #: swing leg's angular momentum about the vertical, which otherwise the stance sole's friction
    #: alone must take (a long swing spins it). 0: torso still, as every demo so far was made
    torso_counter_gain: float = 0.0


def torso_counter_yaw(feet_xy: list, pelvis_xy: np.ndarray, yaw: float, gain: float) -> float:
    """Torso yaw against the legs (``WalkingParams.torso_counter_gain``): ``gain * sum(x * y)`` over the
    soles in the pelvis heading frame, clipped to 1 rad. The left foot ahead (x > 0 at y > 0) or the right
    foot behind turns the torso left, the way a walker's shoulders turn against the hips."""
    if gain == 0.0:
        return 0.0
    back = rot_z(-yaw)[:2, :2]
    rel = [back @ (np.asarray(f, dtype=float) - pelvis_xy) for f in feet_xy]
    return float(np.clip(gain * sum(r[0] * r[1] for r in rel), -1.0, 1.0))


class PreviewController:
    """ZMP preview control of a cart-table model (one horizontal axis; run two)."""

    def __init__(self, dt: float, zc: float, horizon: int, q_e: float = 1.0, r: float = 1e-6) -> None:
        a = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        b = np.array([[dt**3 / 6], [dt * dt / 2], [dt]])
        c = np.array([[1.0, 0.0, -zc / GRAVITY]])
        at = np.block([[np.ones((1, 1)), c @ a], [np.zeros((3, 1)), a]])
        bt = np.vstack([c @ b, b])
        q = np.zeros((4, 4))
        q[0, 0] = q_e
        p = scipy.linalg.solve_discrete_are(at, bt, q, np.array([[r]]))
        s = float(r + (bt.T @ p @ bt)[0, 0])
        k = (bt.T @ p @ at) / s
        self.gi = float(k[0, 0])
        self.gx = k[0, 1:].copy()
        ac = at - bt @ k
        x = -ac.T @ p @ np.array([[1.0], [0.0], [0.0], [0.0]])
        gd = [-self.gi]
        for _ in range(horizon - 1):
            gd.append(float((bt.T @ x)[0, 0]) / s)
            x = ac.T @ x
        self.gd = np.array(gd)
        self.a, self.b, self.c = a, b[:, 0], c[0]
        self.horizon = horizon

    def step(self, state: np.ndarray, err_sum: float, zmp_now: float, zmp_future: np.ndarray) -> tuple:
        """One tick: (next state [pos, vel, acc], new error sum)."""
        err_sum += float(self.c @ state) - zmp_now
        u = -self.gi * err_sum - float(self.gx @ state) - float(self.gd @ zmp_future)
        return self.a @ state + self.b * u, err_sum


def split_ground_wrench(
    f_tot: np.ndarray,
    m_tot: np.ndarray,
    point: np.ndarray,
    centres: dict[str, np.ndarray],
    share: dict[str, float],
    at_soles: bool = False,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each stance foot's (force, moment about its sole centre) from the total ground wrench about
    ``point``: the force split by ``share``; together they give the total wrench back.

    ``at_soles`` False: each foot's moment is its share of the whole wrench taken about its centre, so
    with the feet apart each sole carries an equal and opposite moment (share x distance to ``point`` x
    force) that only cancels between the feet. True: each share acts at its own centre and only the
    moment the centres cannot carry (``point`` off their weighted mean) is split, which is the
    physical split when ``point`` lies between them.
    """
    ref = None
    if at_soles:
        ref = sum(share[s] * centres[s] for s in share)
    out = {}
    for s, w in share.items():
        arm = point - (centres[s] if ref is None else ref)
        out[s] = (w * f_tot, w * (m_tot + np.cross(arm, f_tot)))
    return out


class WalkingController:
    """Turns a velocity command (and arm joint targets) into h1_2 joint targets, every control tick."""

    def __init__(self, env: BimanualEnv, params: WalkingParams | None = None) -> None:
        if not isinstance(env.embodiment, H12Embodiment):
            raise TypeError("the walking controller drives the h1_2 embodiment")
        self.env = env
        self.p = params or WalkingParams()
        self.emb: H12Embodiment = env.embodiment
        self.model = env.model
        self.dt = env.control_dt
        self.plan = mujoco.MjData(self.model)
        self.n_preview = max(2, round(self.p.preview_s / self.dt))
        self.n_ds = max(1, round(self.p.double_support_s / self.dt))
        self.n_step = max(self.n_ds + 2, round(self.p.step_s / self.dt))
        emb = self.emb
        names = emb.action_names
        index = np.arange(len(names))
        self._leg_idx = {s: index[sl] for s, sl in emb.leg_action_slices().items()}
        self._arm_idx = {s: index[sl] for s, sl in emb.arm_action_slices().items()}
        self._torso_idx = names.index("torso")
        jidx = emb.joint_action_index
        self._dof_of_action = np.full(len(names), -1)
        self._dof_of_action[jidx] = emb.joint_dof_index
        self._qadr_of_action = np.full(len(names), -1)
        self._qadr_of_action[jidx] = emb.joint_qpos_index
        self._kp = np.ones(len(names))
        self._kd = np.zeros(len(names))
        self._kp[jidx] = emb.kp
        self._kd[jidx] = emb.kd
        self._bias = np.zeros(self.model.nv)
        self._jacp = np.zeros((3, self.model.nv))
        self._hand_sites = {s: emb.gripper(s).tool_site for s in SIDES}
        self._hand_bodies = {s: emb.gripper(s).body for s in SIDES}
        self.payload_body: int | None = None
        self.payload_mass = 0.0
        #: payload centre relative to the hands' midpoint (heading frame) while carried
        self.payload_offset = np.zeros(3)
        # LIPM height: the CoM height of the nominal walking pose
        home = emb.home_action.astype(np.float64)
        self._set_plan_pose(np.array([0.0, 0.0, self.p.pelvis_height_m]), 0.0, home, nominal=True)
        self.zc = float(self.plan.subtree_com[emb.pelvis_body][2])
        self.preview = PreviewController(self.dt, self.zc, self.n_preview)
        self.omega = np.sqrt(GRAVITY / self.zc)

    # ----- episode -----
    def reset(self) -> None:
        env, emb = self.env, self.emb
        d = env.data
        self.tick = 0
        self.t0: float | None = None
        self.stop_step: int | None = None
        self.first_swing = "left"
        self.feet0 = {}
        for s in SIDES:
            pos, mat = emb.sole_pose(d, s)
            self.feet0[s] = np.array([pos[0], pos[1], yaw_of(mat)])
        self.sole_z = {s: float(emb.sole_pose(d, s)[0][2]) for s in SIDES}
        self.placed: list[np.ndarray] = []
        self.adjust = np.zeros(2)
        com = self.measured_com()
        self.cx = np.array([com[0][0], 0.0, 0.0])
        self.cy = np.array([com[0][1], 0.0, 0.0])
        self.ex = self.ey = 0.0
        self.z0 = float(emb.base_pose(d)[0][2])
        self.offset = np.zeros(2)
        self.q_prev: np.ndarray | None = None
        self.arm_q = {s: emb.home_action[self._arm_idx[s]].astype(np.float64) for s in SIDES}
        self.hand_close = {s: 0.0 for s in SIDES}
        self.height_goal = self.p.pelvis_height_m
        self.z_plan = self.z0

    @property
    def standing(self) -> bool:
        """True when no step is planned or under way (before the gait or after its final step)."""
        if self.t0 is None:
            return True
        j, _ = self.step_of(self.tick)
        return j < 0 or (self.stop_step is not None and j > self.stop_step + 1)

    # ----- footstep plan -----
    def swing_side(self, j: int) -> str:
        other = "right" if self.first_swing == "left" else "left"
        return self.first_swing if j % 2 == 0 else other

    def _time(self, k: int) -> float:
        return k * self.dt

    def _ticks(self, j: int) -> tuple[int, int]:
        """(ticks, double-support ticks) of step j: the same for every step of a commanded walk (a planned
        gait, such as the parkour teacher's, times each step)."""
        return self.n_step, self.n_ds

    def step_of(self, k: int) -> tuple[int, int]:
        """(step index, tick within the step) at tick k; step -1 before the gait starts."""
        if self.t0 is None:
            return -1, 0
        rel = k - self.k0
        if rel < 0:
            return -1, 0
        return self._step_at(rel)

    def _step_at(self, rel: int) -> tuple[int, int]:
        """(step index, tick within the step) ``rel`` ticks after the first step began."""
        return rel // self.n_step, rel % self.n_step

    def predict(self, stance: np.ndarray, side: str, cmd: np.ndarray, final: bool) -> np.ndarray:
        """Landing placement (x, y, yaw) of the swing foot ``side`` from the stance foot's placement."""
        sign = 1.0 if side == "left" else -1.0
        t = self.n_step * self.dt
        if final:
            disp, dyaw = np.array([0.0, sign * self.p.step_width_m]), 0.0
        else:
            disp = np.array([cmd[0] * t, sign * self.p.step_width_m + cmd[1] * t])
            disp[1] = sign * max(sign * disp[1], self.p.min_step_width_m)
            dyaw = cmd[2] * t
        yaw = stance[2] + dyaw
        mid = stance[2] + dyaw / 2
        c, s = np.cos(mid), np.sin(mid)
        return np.array([stance[0] + c * disp[0] - s * disp[1], stance[1] + s * disp[0] + c * disp[1], yaw])

    def placements(self, upto: int, cmd: np.ndarray) -> list[np.ndarray]:
        """Landing placements of steps 0..upto: committed ones, then predicted from the command."""
        out = list(self.placed)
        for j in range(len(out), upto + 1):
            if self.stop_step is not None and j > self.stop_step:
                break
            stance = self.stance_of(j, out)
            final = self.stop_step is not None and j == self.stop_step
            out.append(self.predict(stance, self.swing_side(j), cmd, final))
        return out

    def stance_of(self, j: int, placed: list[np.ndarray]) -> np.ndarray:
        """Placement of the stance foot during step j."""
        if j <= 0:
            return self.feet0["right" if self.swing_side(0) == "left" else "left"]
        return placed[j - 1]

    def feet_at_end(self, placed: list[np.ndarray]) -> dict[str, np.ndarray]:
        feet = dict(self.feet0)
        for j, pl in enumerate(placed):
            feet[self.swing_side(j)] = pl
        return feet

    @staticmethod
    def sole_centre(placement: np.ndarray) -> np.ndarray:
        return placement[:2]

    def zmp_ref(self, k: int, placed: list[np.ndarray]) -> np.ndarray:
        """The ZMP reference at tick k: the feet midpoint before the gait, the stance sole centre in single
        support, a linear transfer over each double support, back to the feet midpoint after the last step."""
        j, i = self.step_of(k)
        mid0 = 0.5 * (self.feet0["left"][:2] + self.feet0["right"][:2])
        if j < 0:
            return mid0
        if self.stop_step is not None and j > self.stop_step:
            feet = self.feet_at_end(placed[: self.stop_step + 1])
            mid = 0.5 * (feet["left"][:2] + feet["right"][:2])
            last = self.stance_of(self.stop_step + 1, placed)[:2]
            ticks = (j - self.stop_step - 1) * self.n_step + i
            s = min(1.0, ticks / (2 * self.n_ds))
            return last + s * (mid - last)
        stance = self.stance_of(j, placed)[:2]
        prev = mid0 if j == 0 else self.stance_of(j - 1, placed)[:2]
        n_ds = self._ticks(j)[1]
        if i < n_ds:
            s = (i + 1) / n_ds
            return prev + s * (stance - prev)
        return stance

    # ----- measurement -----
    def measured_com(self) -> tuple[np.ndarray, np.ndarray]:
        """Whole-body (robot + payload) CoM position and velocity from the simulator."""
        emb, d = self.emb, self.env.data
        c = emb.sensor(d, "com_pos")
        v = emb.sensor(d, "com_vel")
        if self.payload_body is not None and self.payload_mass > 0:
            m_r, m_p = emb.robot_mass, self.payload_mass
            pv = np.empty(6)
            mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_BODY, self.payload_body, pv, 0)
            c = (m_r * c + m_p * d.xipos[self.payload_body]) / (m_r + m_p)
            v = (m_r * v + m_p * pv[3:]) / (m_r + m_p)
        return c, v

    # ----- kinematics on the planning data -----
    def _set_plan_pose(
        self, pelvis: np.ndarray, yaw: float, q: np.ndarray, nominal: bool = False, feet=None
    ) -> None:
        pd = self.plan
        b = self.emb.base_qadr
        pd.qpos[b : b + 3] = pelvis
        pd.qpos[b + 3 : b + 7] = yaw_quat(yaw)
        if nominal:
            for s in SIDES:
                sole = np.array([0.03, 0.1 if s == "left" else -0.1, 0.0])
                q[self._leg_idx[s]] = leg_ik(s, pelvis, np.eye(3), sole, np.eye(3))
        jidx = self.emb.joint_action_index
        pd.qpos[self._qadr_of_action[jidx]] = q[jidx]
        mujoco.mj_kinematics(self.model, pd)
        mujoco.mj_comPos(self.model, pd)

    def _payload_shift(self) -> np.ndarray:
        """``payload_offset`` in the world frame of the planned pelvis heading."""
        yaw = yaw_of(self.plan.xmat[self.emb.pelvis_body].reshape(3, 3))
        return np.array([*rot_z(yaw)[:2, :2] @ self.payload_offset[:2], self.payload_offset[2]])

    def plan_com(self) -> np.ndarray:
        """Planned whole-body CoM on the planning data (payload carried at ``payload_offset``)."""
        c = self.plan.subtree_com[self.emb.pelvis_body].copy()
        if self.payload_mass > 0:
            hands = 0.5 * sum(self.plan.site_xpos[self._hand_sites[s]] for s in SIDES)
            m_r, m_p = self.emb.robot_mass, self.payload_mass
            c = (m_r * c + m_p * (hands + self._payload_shift())) / (m_r + m_p)
        return c

    # ----- the tick -----
    def act(self, cmd: np.ndarray, walk: bool) -> np.ndarray:
        """Joint targets for the next control interval.

        ``cmd`` is (vx, vy, yaw rate) in the heading frame; ``walk`` False asks the gait to stop (or
        not start).
        """
        p, emb = self.p, self.emb
        k = self.tick
        t = self._time(k)
        cmd = np.asarray(cmd, dtype=np.float64)
        # start / stop decisions
        if walk and self.t0 is None and t >= p.crouch_s - p.start_lead_s:
            self.first_swing = "left" if (cmd[1] > 0 or (cmd[1] == 0 and cmd[2] >= 0)) else "right"
            self.k0 = k + round(p.start_lead_s / self.dt)
            self.t0 = self.k0 * self.dt
        j_now, i_now = self.step_of(k)
        if not walk and self.t0 is not None and self.stop_step is None:
            # the step after the current one (or the current one, if its swing has not begun) is the last
            self.stop_step = max(0, j_now + (1 if i_now >= self.n_ds else 0))
        # commit the current step's landing at the start of its swing
        placed = self.placements(j_now + 4 + self.n_preview // self.n_step, cmd)
        swing_begins = j_now >= 0 and len(self.placed) <= j_now and i_now >= self.n_ds - 1
        if swing_begins and (self.stop_step is None or j_now <= self.stop_step):
            self.placed.append(placed[j_now])
            self.adjust = np.zeros(2)
        # CoM plan (preview control on both axes)
        zx = np.array([self.zmp_ref(k + n, placed) for n in range(self.n_preview + 1)])
        self.cx, self.ex = self.preview.step(self.cx, self.ex, zx[0, 0], zx[1:, 0])
        self.cy, self.ey = self.preview.step(self.cy, self.ey, zx[0, 1], zx[1:, 1])
        com_ref = np.array([self.cx[0], self.cy[0]])
        vel_ref = np.array([self.cx[1], self.cy[1]])
        zmp_plan = np.array([self.preview.c @ self.cx, self.preview.c @ self.cy])

        # feet targets at the end of this tick
        feet_now, swing, swing_s = self._feet_targets(k + 1, placed)
        # pelvis pose
        yaws = [feet_now[s][2] for s in SIDES]
        yaw = mean_angle(*yaws)
        s_crouch = min_jerk(min(1.0, (t + self.dt) / p.crouch_s))
        if s_crouch < 1.0:
            z = self.z0 + s_crouch * (p.pelvis_height_m - self.z0)
        else:
            # later height changes (crouching to reach low; terrain) at up to height_rate_mps
            dz = p.height_rate_mps * self.dt
            z = self.z_plan + float(np.clip(self.height_goal - self.z_plan, -dz, dz))
        self.z_plan = z
        q = emb.home_action.astype(np.float64)
        feet_xy = [feet_now[s][:2] for s in SIDES]
        q[self._torso_idx] = torso_counter_yaw(feet_xy, com_ref, yaw, p.torso_counter_gain)
        for s in SIDES:
            q[self._arm_idx[s]] = self.arm_q[s]
        for _ in range(2):
            pelvis = np.array([com_ref[0] + self.offset[0], com_ref[1] + self.offset[1], z])
            pmat = rot_z(yaw)
            for s in SIDES:
                fx, fy, fyaw = feet_now[s][:3]
                sole = np.array([fx, fy, self.sole_z[s] + feet_now[s][3]])
                q[self._leg_idx[s]] = leg_ik(s, pelvis, pmat, sole, rot_z(fyaw))
            self._set_plan_pose(pelvis, yaw, q)
            self.offset += com_ref - self.plan_com()[:2]

        # balance feedback: CoM error relative to the stance foot moves the ZMP
        c_m, v_m = self.measured_com()
        stance_sides = [s for s in SIDES if s != swing]
        # The real robot drifts from the plan (feet slip, mostly in yaw, while turning), so the CoM is
        # compared with the plan relative to the stance feet: measured CoM about the measured feet, turned
        # by the feet's yaw error into the plan's frame, against the planned CoM about the planned feet.
        anchor_m, anchor_p, dyaw = np.zeros(2), np.zeros(2), 0.0
        for s in stance_sides:
            pos_m, mat_m = emb.sole_pose(self.env.data, s)
            anchor_m += pos_m[:2] / len(stance_sides)
            anchor_p += self.plan.site_xpos[emb.sole_site[s]][:2] / len(stance_sides)
            mat_p = self.plan.site_xmat[emb.sole_site[s]].reshape(3, 3)
            dyaw += wrap_angle(yaw_of(mat_m) - yaw_of(mat_p)) / len(stance_sides)
        back = rot_z(-dyaw)[:2, :2]
        e_pos = back @ (c_m[:2] - anchor_m) - (com_ref - anchor_p)
        e_vel = back @ v_m[:2] - vel_ref
        zmp_cmd = self.support_clamp(zmp_plan + p.zmp_gain_pos * e_pos + p.zmp_gain_vel * e_vel, swing)
        # planned accelerations: joints by finite differences, base from the pendulum about the ZMP
        if self.q_prev is None:
            self.q_prev = q.copy()
            self.qd_prev = np.zeros_like(q)
        qd = (q - self.q_prev) / self.dt
        pd = self.plan
        pd.qacc[:] = 0.0
        jidx = emb.joint_action_index
        pd.qacc[self._dof_of_action[jidx]] = ((qd - self.qd_prev) / self.dt)[jidx]
        b = emb.base_dofadr
        pd.qacc[b : b + 2] = self.omega**2 * (com_ref - zmp_cmd)
        self.qd_prev = qd
        tau = self._feedforward(zmp_cmd, swing)
        # pelvis posture feedback: a tilted pelvis is turned back by the stance hips
        _, pmat_m = emb.base_pose(self.env.data)
        rel = pmat.T @ pmat_m
        roll, pitch = np.arctan2(rel[2, 1], rel[2, 2]), -np.arcsin(np.clip(rel[2, 0], -1.0, 1.0))
        gyro = emb.sensor(self.env.data, "imu_gyro")
        for s in stance_sides:
            leg = self._leg_idx[s]
            tau[leg[1]] += (p.posture_kp * roll + p.posture_kd * gyro[0]) / len(stance_sides)
            tau[leg[2]] += (p.posture_kp * pitch + p.posture_kd * gyro[1]) / len(stance_sides)
        if swing is not None and p.swing_from_measured:
            fx, fy, fyaw = feet_now[swing][:3]
            sole = np.array([fx, fy, self.sole_z[swing] + feet_now[swing][3]])
            q[self._leg_idx[swing]] = leg_ik(swing, pelvis, pmat_m, sole, rot_z(fyaw))
        if swing is not None and p.step_gain > 0:
            self.adjust = p.step_gain * (e_pos + e_vel / self.omega)

        # PD targets carrying the feed-forward torque
        self.q_prev = q.copy()
        action = q + (tau + self._kd * qd) / self._kp
        for s in SIDES:
            action[emb.gripper_action_index(s)] = self.hand_close[s]
        self.tick += 1
        self.debug = {"com_ref": com_ref, "zmp_cmd": zmp_cmd, "e_pos": e_pos, "swing": swing, "s": swing_s}
        return action

    def _feet_targets(
        self, k: int, placed: list[np.ndarray]
    ) -> tuple[dict[str, np.ndarray], str | None, float]:
        """Per foot (x, y, yaw, lift) at tick k, the swinging side (or None) and the swing phase 0..1."""
        j, i = self.step_of(k)
        feet = self.feet_at_end(placed[: max(j, 0)])
        out = {s: np.array([*feet[s], 0.0]) for s in SIDES}
        if j < 0 or i < self.n_ds or (self.stop_step is not None and j > self.stop_step):
            return out, None, 0.0
        side = self.swing_side(j)
        if j >= len(placed):
            return out, None, 0.0
        s = (i - self.n_ds + 1) / (self.n_step - self.n_ds)
        start, land = feet[side], placed[j].copy()
        land[:2] += self.adjust
        m = min_jerk(s)
        dyaw = wrap_angle(land[2] - start[2])
        lift = self.p.swing_height_m * 16.0 * s * s * (1.0 - s) ** 2
        out[side] = np.array([*(start[:2] + m * (land[:2] - start[:2])), start[2] + m * dyaw, lift])
        return out, side, s

    def support_clamp(self, zmp: np.ndarray, swing: str | None) -> np.ndarray:
        """``zmp`` moved into the planned support area (the stance sole, or the band between both soles)."""
        pd, emb = self.plan, self.emb
        lim = FOOT_HALF - self.p.zmp_margin_m
        stance = [s for s in SIDES if s != swing]
        centres = {s: pd.site_xpos[emb.sole_site[s]][:2].copy() for s in SIDES}
        mats = {s: pd.site_xmat[emb.sole_site[s]].reshape(3, 3)[:2, :2] for s in SIDES}
        if len(stance) == 1:
            s = stance[0]
            local = np.clip(mats[s].T @ (zmp - centres[s]), -lim, lim)
            return centres[s] + mats[s] @ local
        a, b = centres["left"], centres["right"]
        ab = b - a
        lam = float(np.clip(np.dot(zmp - a, ab) / max(np.dot(ab, ab), 1e-9), 0.0, 1.0))
        base = a + lam * ab
        s = "left" if lam < 0.5 else "right"
        local = np.clip(mats[s].T @ (zmp - base), -lim, lim)
        return base + mats[s] @ local

    def _feedforward(self, zmp: np.ndarray, swing: str | None) -> np.ndarray:
        """Joint torques (action layout) for the planned motion with the ground reaction centred at ``zmp``.

        Recursive Newton-Euler on the planned pose and accelerations gives the generalized forces the
        motion needs; the six rows of the floating base can only come from the ground, so they fix the
        total ground wrench (about ``zmp``), which is split between the stance feet; each joint then gets its
        Newton-Euler torque minus the Jacobian-transpose of its foot's share (and of the payload's weight at
        the hands). This is where the swing leg's and the arms' reactions reach the stance leg.
        """
        model, pd, emb = self.model, self.plan, self.emb
        nv = model.nv
        gen = np.zeros(nv)
        mujoco.mj_rne(model, pd, 1, gen)
        jacr = np.zeros((3, nv))
        if self.payload_mass > 0:
            # half the payload's weight on each palm, below the payload's centre (so the wrists and
            # shoulders also get the moment of a payload carried ahead of the palm centres)
            force = np.array([0.0, 0.0, -0.5 * self.payload_mass * GRAVITY])
            shift = self._payload_shift()
            shift[2] = 0.0
            for s in SIDES:
                point = pd.site_xpos[self._hand_sites[s]] + shift
                mujoco.mj_jac(model, pd, self._jacp, None, point, self._hand_bodies[s])
                gen -= self._jacp.T @ force
        fb = slice(emb.base_dofadr, emb.base_dofadr + 6)
        point = np.array([zmp[0], zmp[1], 0.5 * sum(pd.site_xpos[emb.sole_site[s]][2] for s in SIDES)])
        mujoco.mj_jac(model, pd, self._jacp, jacr, point, emb.pelvis_body)
        j6 = np.vstack([self._jacp[:, fb], jacr[:, fb]])
        wrench = np.linalg.solve(j6.T, gen[fb])
        f_tot, m_tot = wrench[:3], wrench[3:]
        stance = [s for s in SIDES if s != swing]
        centres = {s: pd.site_xpos[emb.sole_site[s]].copy() for s in SIDES}
        if len(stance) == 2:
            a, b = centres["left"][:2], centres["right"][:2]
            ab = b - a
            lam = float(np.clip(np.dot(zmp - a, ab) / max(np.dot(ab, ab), 1e-9), 0.0, 1.0))
            share = {"left": 1.0 - lam, "right": lam}
        else:
            share = {stance[0]: 1.0}
        split = split_ground_wrench(f_tot, m_tot, point, centres, share, self.p.shares_at_soles)
        for s, (f, m) in split.items():
            mujoco.mj_jac(model, pd, self._jacp, jacr, centres[s], emb.foot_body[s])
            gen -= self._jacp.T @ f + jacr.T @ m
        tau = np.zeros(len(emb.action_names))
        jidx = emb.joint_action_index
        tau[jidx] = gen[self._dof_of_action[jidx]]
        return tau


class WalkExpert(Expert):
    """Follows the walk task's velocity command with the walking controller; arms idle or reaching.

    With the task's ``arm_task="reach"`` the hands follow the task's pelvis-relative hand targets: each new
    target is approached on a min-jerk path over ``reach_move_s`` (pelvis-relative, heading frame), solved
    every tick by arm IK on the measured body. The walking controller plans with those arm joints, so the
    whole-body CoM it places over the ZMP plan, and its inverse-dynamics feed-forward, include the arms'
    mass and motion.
    """

    name = "walk"
    #: the walking controller is written for this robot (its closed-form leg IK and foot geometry)
    embodiments = ("h1_2",)
    #: every tick feeds back the measured CoM, stance feet, pelvis tilt and gyro, and moves the next
    #: footstep by the measured CoM error (``step_gain``), so its action fits the state it is in
    labels_any_state = True

    #: seconds to move a hand to a new reach target
    reach_move_s: float = 0.8
    #: arm joint speed limit of the reach (rad/s): keeps an IK jump from kicking the body
    arm_speed_rad_s: float = 3.0

    def __init__(self, env: BimanualEnv, noise_m: float = 0.0, params: WalkingParams | None = None) -> None:
        super().__init__(env, noise_m)
        if noise_m > 0:
            # a balance controller has no waypoints to perturb; silently recording clean demos would mislead
            raise ValueError(
                "the humanoid experts take no waypoint noise (--noise must be 0; --action-noise perturbs "
                "the executed joint targets)"
            )
        self.controller = WalkingController(env, params)

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self.controller.reset()
        self._steps = 0
        self._hand_goal: np.ndarray | None = None
        self._hand_from = np.array([self._hand_rel(s) for s in SIDES])
        self._move_start = 0
        self._arm_rest = {s: self.controller.arm_q[s].copy() for s in SIDES}

    @property
    def done(self) -> bool:
        return self._steps >= self.env.task.config.episode_steps

    def command(self) -> tuple[np.ndarray, bool]:
        cmd = self.env.task.command(self.env.data)
        return cmd, bool(np.any(np.abs(cmd) > 1e-3))

    def _heading_rel(self, point: np.ndarray) -> np.ndarray:
        """A world point relative to the measured pelvis, in the heading frame."""
        pos, mat = self.env.embodiment.base_pose(self.env.data)
        return rot_z(yaw_of(mat)).T @ (point - pos)

    def _hand_rel(self, side: str) -> np.ndarray:
        """A hand's position relative to the pelvis, in the heading frame."""
        return self._heading_rel(self.env.embodiment.effector_pose(self.env.data, side)[0])

    def track_hand_targets(self, targets: np.ndarray) -> None:
        """Move the controller's arm joints along min-jerk paths to ``targets`` (2, 3), pelvis-relative."""
        env, ctl = self.env, self.controller
        if self._hand_goal is None or not np.allclose(targets, self._hand_goal):
            if self._hand_goal is not None:
                self._hand_from = np.array([self._hand_rel(s) for s in SIDES])
            self._hand_goal = targets.copy()
            self._move_start = self._steps
        s = min_jerk(min(1.0, (self._steps - self._move_start) * env.control_dt / self.reach_move_s))
        pos, mat = env.embodiment.base_pose(env.data)
        rot = rot_z(yaw_of(mat))
        max_dq = self.arm_speed_rad_s * env.control_dt
        for i, side in enumerate(SIDES):
            rel = self._hand_from[i] + s * (self._hand_goal[i] - self._hand_from[i])
            res = env.embodiment.solve_ik(
                env.model,
                env.data,
                side,
                pos + rot @ rel,
                None,
                q_init=ctl.arm_q[side],
                max_iters=8,
                q_rest=self._arm_rest[side],
            )
            ctl.arm_q[side] = ctl.arm_q[side] + np.clip(res.qpos - ctl.arm_q[side], -max_dq, max_dq)

    def act(self, obs: dict) -> np.ndarray:
        cmd, walk = self.command()
        targets = self.env.task.hand_targets(self.env.data)
        if targets is not None:
            self.track_hand_targets(targets)
        action = self.controller.act(cmd, walk)
        self._steps += 1
        return action.astype(np.float32)


class WalkAndReachExpert(WalkExpert):
    """Walks to the task's walk target, stops, crouches and brings the nearer hand to the reach point.

    After the last step the pelvis lowers to ``reach_height_m`` (the controller keeps the whole-body CoM
    over the feet while it does), then, once settled, the hand on the reach point's side moves on a
    min-jerk path to it (null-space-regularised arm IK every tick); the controller plans with the
    reaching arm, so its CoM matching shifts the pelvis back as the arm goes forward.

    The side is chosen when the reach starts, from the point's side of the measured pelvis (heading
    frame), which a policy sees (``reach_point_y`` of the task's state), not from the point's world y:
    where the robot stopped a few cm beside the centre line, the two differ for points near it, and a
    label from the world y would be the other arm than the one the learner's observation points to.
    """

    name = "walk_and_reach"

    #: pelvis height while reaching down to table height (m)
    reach_height_m = 0.88
    #: the hand first goes to a point ``above_m`` behind and above the reach point (clearing the table
    #: edge), closing into a fist so the fingers do not hang into the table top, then down onto the point
    above_m = (-0.08, 0.0, 0.1)
    lift_s = 1.2
    reach_s = 1.0
    #: wait this long after the last step before reaching (the CoM settles over the feet, the crouch ends)
    settle_s = 1.2

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)
        self._reach_start: int | None = None
        self._stood: int | None = None
        self.side = self._point_side()

    def _point_side(self) -> str:
        """The arm on the reach point's side of the measured pelvis (heading frame)."""
        return "left" if self._heading_rel(self.env.task.reach_point)[1] >= 0 else "right"

    def act(self, obs: dict) -> np.ndarray:
        env, ctl = self.env, self.controller
        cmd = env.task.command(env.data)
        walk = not env.task.arrived
        if not walk and ctl.standing:
            ctl.height_goal = self.reach_height_m
            if self._stood is None:
                self._stood = self._steps
        if self._stood is not None and (self._steps - self._stood) * env.control_dt >= self.settle_s:
            if self._reach_start is None:
                self._reach_start = self._steps
                self.side = self._point_side()
                self._hand0, _ = env.embodiment.effector_pose(env.data, self.side)
            eff = self.side
            t = (self._steps - self._reach_start) * env.control_dt
            point = env.task.reach_point
            above = point + np.array(self.above_m)
            if t < self.lift_s:
                target = self._hand0 + min_jerk(t / self.lift_s) * (above - self._hand0)
            else:
                target = above + min_jerk(min(1.0, (t - self.lift_s) / self.reach_s)) * (point - above)
            ctl.hand_close[self.side] = min(1.0, t / self.lift_s)
            res = env.embodiment.solve_ik(
                env.model,
                env.data,
                eff,
                target,
                None,
                q_init=ctl.arm_q[self.side],
                q_rest=self._arm_rest[self.side],
            )
            max_dq = self.arm_speed_rad_s * env.control_dt
            ctl.arm_q[self.side] = ctl.arm_q[self.side] + np.clip(
                res.qpos - ctl.arm_q[self.side], -max_dq, max_dq
            )
        action = ctl.act(cmd, walk)
        self._steps += 1
        return action.astype(np.float32)


class CarryExpert(WalkExpert):
    """Walks like ``WalkExpert`` carrying the box on the upturned palms (the task's carry arm pose).

    The grip is a support grasp: the box's weight rests on both palms, the fingers close half-way so they
    stand up in front of the box and the thumbs come up against its sides; the controller knows the
    payload's mass (from the task config) and where it is carried, so the planned whole-body CoM, the
    arms' feed-forward torques and the ground-reaction split all include it.
    """

    name = "carry"

    #: hand closure while carrying (fingers curled up in front of the box, thumbs at its sides)
    grip_close = 0.6
    grip_s = 0.5

    def reset(self, rng: np.random.Generator) -> None:
        super().reset(rng)
        env, ctl = self.env, self.controller
        task = env.task
        if task.has_payload:
            ctl.payload_body = task.payload_body
            ctl.payload_mass = task.config.payload_mass_kg
            ctl.payload_offset = task.hold_offset()
        for s in SIDES:
            ctl.arm_q[s] = task.carry_arm_qpos(s)

    def act(self, obs: dict) -> np.ndarray:
        close = self.grip_close if self.env.task.has_payload else 0.0
        ramp = min(1.0, self._steps * self.env.control_dt / self.grip_s)
        for s in SIDES:
            self.controller.hand_close[s] = close * ramp
        return super().act(obs)
