"""Damped-least-squares inverse kinematics of one site over one chain of joints: the IK every embodiment uses.

``SiteIK`` is bound once per effector (its tool site, the chain's qpos / qvel addresses and joint ranges)
and solves on a scratch ``MjData``, so the simulation's own data is never touched. One iteration:

* error: the site's position error and, unless only a position is asked for, its rotation error
  (``mju_subQuat``, in the world frame) scaled by ``rot_weight``;
* step: ``dq = J+ e`` with the weighted damped pseudo-inverse ``J+ = W J^T (J W J^T + d^2 I)^-1`` (``W`` the
  inverse joint costs: a costly joint moves only when the cheap ones cannot do it);
* posture: with a rest posture, ``dq += (I - J+ J) k (q_rest - q)`` pulls the redundant directions towards
  it without disturbing the task (written ``J+ (e - J p) + p`` with ``p = k (q_rest - q)``);
* the step is capped at ``max_step_rad`` (norm) and the joints are clipped to their ranges.

It stops once the position error is below ``pos_tol_m`` and the rotation error below ``rot_tol_rad``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class IKResult:
    """Joint solution of an inverse-kinematics query and its final residuals."""

    qpos: np.ndarray
    pos_err_m: float
    rot_err_rad: float

    @property
    def converged(self) -> bool:
        return self.pos_err_m < 1e-3 and self.rot_err_rad < 1e-2


class SiteIK:
    """DLS IK for the tool site ``site`` driven by the joints at ``qadr`` / ``dofadr``.

    Args:
        model: the compiled model.
        site: site id of the tool point.
        qadr, dofadr: qpos and qvel addresses of the chain's (hinge or slide) joints, in order.
        joint_range: (n, 2) joint limits the solution is clipped to.
        joint_cost: relative cost of moving each joint (default: all 1).
        scratch: an ``MjData`` of ``model`` to solve on (shared between the effectors of one robot);
            a new one by default.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        site: int,
        qadr: np.ndarray,
        dofadr: np.ndarray,
        joint_range: np.ndarray,
        joint_cost: np.ndarray | None = None,
        scratch: mujoco.MjData | None = None,
    ) -> None:
        self.model = model
        self.site = int(site)
        self.qadr = np.asarray(qadr, dtype=int)
        self.dofadr = np.asarray(dofadr, dtype=int)
        self.joint_range = np.asarray(joint_range, dtype=np.float64).reshape(len(self.qadr), 2)
        cost = np.ones(len(self.qadr)) if joint_cost is None else np.asarray(joint_cost, dtype=np.float64)
        if cost.shape != (len(self.qadr),) or np.any(cost <= 0):
            raise ValueError(f"joint_cost needs {len(self.qadr)} positive values, got {joint_cost!r}")
        self.weight = 1.0 / cost
        self._data = scratch if scratch is not None else mujoco.MjData(model)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def solve(
        self,
        data: mujoco.MjData,
        pos: np.ndarray,
        mat: np.ndarray | None = None,
        q_init: np.ndarray | None = None,
        *,
        max_iters: int,
        damping: float,
        rot_weight: float = 0.5,
        q_rest: np.ndarray | None = None,
        rest_gain: float = 0.0,
        max_step_rad: float = 0.5,
        pos_tol_m: float = 1e-4,
        rot_tol_rad: float = 1e-3,
    ) -> IKResult:
        """Joint values of the chain that put the site at ``pos`` (and rotation ``mat``; None: any).

        ``data`` supplies the rest of the configuration and the start (unless ``q_init`` is given); it is
        not modified. Rotation residuals are reported as 0 for a position-only solve.
        """
        model, d, sid = self.model, self._data, self.site
        jacp, jacr = self._jacp, self._jacr
        qadr, dofadr, lo, hi = self.qadr, self.dofadr, self.joint_range[:, 0], self.joint_range[:, 1]
        d.qpos[:] = data.qpos
        q = np.array(data.qpos[qadr] if q_init is None else q_init, dtype=np.float64)
        target = np.asarray(pos)
        target_quat = cur_quat = rot_local = None
        if mat is not None:
            target_quat, cur_quat, rot_local = np.empty(4), np.empty(4), np.empty(3)
            mujoco.mju_mat2Quat(target_quat, np.asarray(mat, dtype=np.float64).reshape(9))
        n_err = 3 if mat is None else 6
        damp_eye = damping**2 * np.eye(n_err)
        rest = None if q_rest is None else np.asarray(q_rest, dtype=np.float64)
        pos_err = rot_err = np.inf
        for _ in range(max_iters):
            d.qpos[qadr] = q
            mujoco.mj_kinematics(model, d)
            mujoco.mj_comPos(model, d)
            err_p = target - d.site_xpos[sid]
            pos_err = float(np.linalg.norm(err_p))
            if mat is None:
                rot_err = 0.0
            else:
                site_mat = d.site_xmat[sid]
                mujoco.mju_mat2Quat(cur_quat, site_mat)
                mujoco.mju_subQuat(rot_local, target_quat, cur_quat)
                err_r = site_mat.reshape(3, 3) @ rot_local
                rot_err = float(np.linalg.norm(err_r))
            if pos_err < pos_tol_m and rot_err < rot_tol_rad:
                break
            mujoco.mj_jacSite(model, d, jacp, jacr, sid)
            if mat is None:
                jac, err = jacp[:, dofadr], err_p
            else:
                jac = np.vstack([jacp[:, dofadr], jacr[:, dofadr]])
                err = np.concatenate([err_p, rot_weight * err_r])
                jac[3:] *= rot_weight
            # J W J^T is symmetric, so W J^T (J W J^T + d^2 I)^-1 is one linear solve
            jw = jac * self.weight
            pinv = np.linalg.solve(jw @ jac.T + damp_eye, jw).T
            if rest is None:
                dq = pinv @ err
            else:
                pull = rest_gain * (rest - q)
                dq = pinv @ (err - jac @ pull) + pull
            step = np.linalg.norm(dq)
            if step > max_step_rad:
                dq *= max_step_rad / step
            q = np.clip(q + dq, lo, hi)
        return IKResult(qpos=q, pos_err_m=pos_err, rot_err_rad=rot_err)
