"""Contact queries shared by tasks: which groups of geoms (object, table, a gripper) touch each other.

Geoms are tagged with bit flags once per model (``geom_lut``); each step's active contacts are mapped to
their flags (``contact_codes``) and queried per pair of groups (``touching``), with no Python loop over
contacts.
"""

from __future__ import annotations

import mujoco
import numpy as np


def geom_lut(model: mujoco.MjModel, groups: dict[int, np.ndarray | int]) -> np.ndarray:
    """An array mapping geom id -> bit flag of the group it belongs to (0 for the rest)."""
    lut = np.zeros(model.ngeom, dtype=np.int64)
    for flag, ids in groups.items():
        lut[np.atleast_1d(ids)] |= flag
    return lut


def contact_codes(data: mujoco.MjData, lut: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group flags of both geoms of every active contact."""
    n = data.ncon
    return lut[data.contact.geom1[:n]], lut[data.contact.geom2[:n]]


def touching(codes: tuple[np.ndarray, np.ndarray], a: int, b: int) -> bool:
    """True if any active contact joins group flag ``a`` with group flag ``b``."""
    c1, c2 = codes
    return bool(np.any((((c1 & a) != 0) & ((c2 & b) != 0)) | (((c1 & b) != 0) & ((c2 & a) != 0))))
