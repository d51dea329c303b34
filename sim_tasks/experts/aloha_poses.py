"""Tool orientations and heading helpers shared by the experts that drive the ``aloha`` embodiment family.

Tool frame: x along the approach (out of the palm, between the fingers), y the fingers' closing axis.
"""

from __future__ import annotations

import numpy as np

from sim_tasks.env import BimanualEnv
from sim_tasks.geometry import wrap_angle


def heading_change(env: BimanualEnv, side: str, point: np.ndarray) -> float:
    """Waist yaw (rad) that turns ``side``'s arm from its current heading to face ``point`` (xy)."""
    base, _ = env.embodiment.arm_base(env.data, side)
    tool, _ = env.embodiment.effector_pose(env.data, side)
    now = np.arctan2(tool[1] - base[1], tool[0] - base[0])
    want = np.arctan2(point[1] - base[1], point[0] - base[0])
    return wrap_angle(want - now)


#: right tool pointing down (-z), fingers closing along world y
RIGHT_DOWN = np.column_stack([(0.0, 0.0, -1.0), (0.0, -1.0, 0.0), (-1.0, 0.0, 0.0)])
#: left tool pointing +x, fingers closing along world y
LEFT_FORWARD = np.eye(3)
