"""A chessboard calibration target for the MuJoCo scene."""

from __future__ import annotations

import mujoco
import numpy as np

from fruitservo.geometry import Array


def add_chessboard(spec: mujoco.MjSpec, T_world_board: Array, inner_cols: int, inner_rows: int, square_m: float) -> None:
    """A flat chessboard of ``(inner_cols + 1) x (inner_rows + 1)`` squares on a white plate, facing +z of its frame."""
    cols, rows = inner_cols + 1, inner_rows + 1
    spec.add_texture(name="chess", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=[0.02, 0.02, 0.02], rgb2=[0.98, 0.98, 0.98], width=1024, height=1024)
    material = spec.add_material(name="chess", texrepeat=[cols / 2.0, rows / 2.0], texuniform=False, specular=0.0,
                                 shininess=0.0, emission=0.6)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "chess"
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T_world_board[:3, :3]).reshape(9))
    body = spec.worldbody.add_body(name="chessboard", pos=T_world_board[:3, 3], quat=quat)
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[cols * square_m / 2, rows * square_m / 2, 0.01], material="chess")
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[cols * square_m / 2 + 2 * square_m, rows * square_m / 2 + 2 * square_m, 0.002],
                  pos=[0, 0, -0.003], rgba=[1, 1, 1, 1])
