"""Importing sim_tasks picks headless EGL rendering when the user exported no MUJOCO_GL."""

from __future__ import annotations

import os
import subprocess
import sys

# The README's env snippet, as a new user runs it: no MUJOCO_GL in the environment.
SNIPPET = """
import os
import gymnasium as gym
import sim_tasks
env = gym.make(
    "sim_tasks/CubeTransfer-v1", obs_type="pixels_agent_pos", cameras=("top",), image_size=(48, 64)
)
obs, _ = env.reset(seed=0)
img = obs["pixels"]["top"]
print(os.environ["MUJOCO_GL"], img.shape, int(img.std() > 5))
"""


def test_rendering_works_without_mujoco_gl_exported():
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    res = subprocess.run(
        [sys.executable, "-c", SNIPPET], env=env, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == ["egl", "(48,", "64,", "3)", "1"]


def test_an_explicit_mujoco_gl_wins():
    env = {**os.environ, "MUJOCO_GL": "disable"}
    code = "import os, sim_tasks; print(os.environ['MUJOCO_GL'])"
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "disable", res.stderr[-2000:]
