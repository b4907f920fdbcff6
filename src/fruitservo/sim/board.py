"""Calibration targets for the MuJoCo scene: a chessboard and a ChArUco board."""

from __future__ import annotations

import mujoco
import numpy as np

from fruitservo.calibration import Board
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


def add_charuco(spec: mujoco.MjSpec, T_world_board: Array, board: Board, texture_png: str, px_per_square: int = 120) -> None:
    """A ChArUco board on a white plate, facing +z of its frame, its printed image written to ``texture_png``
    (MuJoCo reads textures from files). The plate's frame is at the board's centre; OpenCV's board frame
    starts at a corner of the first square."""
    import cv2

    size = (board.cols * px_per_square, board.rows * px_per_square)
    image = board.charuco().generateImage(size, marginSize=0)
    cv2.imwrite(texture_png, image)
    spec.add_texture(name="charuco", type=mujoco.mjtTexture.mjTEXTURE_2D, file=texture_png)
    material = spec.add_material(name="charuco", texrepeat=[1, 1], texuniform=False, specular=0.0, shininess=0.0,
                                 emission=0.6)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "charuco"
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T_world_board[:3, :3]).reshape(9))
    w, h = board.cols * board.square_m / 2, board.rows * board.square_m / 2
    body = spec.worldbody.add_body(name="charuco", pos=T_world_board[:3, 3], quat=quat)
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[w, h, 0.01], material="charuco")
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[w + 2 * board.square_m, h + 2 * board.square_m, 0.002],
                  pos=[0, 0, -0.003], rgba=[1, 1, 1, 1])
