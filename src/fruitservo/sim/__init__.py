"""Simulated engines. MuJoCo renders offscreen: EGL unless the user chose another backend (osmesa)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # must be set before mujoco is first imported
