"""Calibration recovers known intrinsics and a known hand-eye transform from rendered chessboards and
ChArUco boards (a ChArUco board calibrates from views that show only part of it, where a chessboard
gives nothing); the OpenCV camera source undistorts with a calibration file."""

import json
import math

import fruitservo.sim  # noqa: F401, I001  (selects the offscreen GL backend before mujoco loads)
import cv2
import mujoco
import numpy as np
import pytest

from fruitservo.backends.camera import Intrinsics, OpenCVCamera, load_intrinsics, save_intrinsics
from fruitservo.calibration import Board, calibrate_camera, calibrate_hand_eye, find_corners, hand_eye_error
from fruitservo.cli import main
from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.geometry import T_from_xyz_rpy, make_T, rot_x, rot_y, rot_z
from fruitservo.sim.board import add_charuco, add_chessboard
from fruitservo.sim.layout import SceneLayout
from fruitservo.sim.scene import build_scene, vertical_fov_deg
from fruitservo.sim.scenarios import PAPER_START_Q_DEG

COLS, ROWS, SQUARE = 9, 6, 0.025
CHESSBOARD = Board("chessboard", COLS, ROWS, SQUARE)
CHARUCO = Board("charuco", 10, 7, 0.025, 0.018)
CAM = FruitservoConfig().camera


def add_board(spec, T_world_board, board, folder):
    if board.kind == "chessboard":
        add_chessboard(spec, T_world_board, board.cols, board.rows, board.square_m)
    else:
        add_charuco(spec, T_world_board, board, str(folder / "charuco.png"))


def render(model, data, camera="cam"):
    option = mujoco.MjvOption()
    option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = 0  # no drawn laser ray across the board
    with mujoco.Renderer(model, CAM.height_px, CAM.width_px) as renderer:
        renderer.update_scene(data, camera=camera, scene_option=option)
        return renderer.render().copy()


def write_views(folder, images):
    """The images as PNG files in a new ``folder``, as the calibrate command reads them."""
    folder.mkdir()
    for k, image in enumerate(images):
        cv2.imwrite(str(folder / f"view{k:02d}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return folder


def board_views(folder, board=CHESSBOARD, n=14, seed=0, partial=False):
    """A fixed camera at the origin and the board at random tilts and places in front of it; ``partial``
    puts each board 0.2-0.26 m away and shifted so that part of it is outside the image."""
    rng = np.random.default_rng(seed)
    images = []
    for _ in range(n):
        R = rot_x(math.pi) @ rot_x(rng.uniform(-0.5, 0.5)) @ rot_y(rng.uniform(-0.5, 0.5)) @ rot_z(rng.uniform(-0.3, 0.3))
        spec = mujoco.MjSpec()
        spec.visual.quality.offsamples = 8  # anti-aliased edges, as a real lens gives
        spec.visual.headlight.ambient = [0.5] * 3
        if partial:
            shift = rng.choice([-1, 1], 2) * rng.uniform(0.1, 0.14, 2)
            place = [shift[0], shift[1] * 0.7, rng.uniform(0.2, 0.26)]
        else:
            place = [rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04), rng.uniform(0.3, 0.5)]
        add_board(spec, make_T(R, place), board, folder)
        quat = np.zeros(4)
        mujoco.mju_axisAngle2Quat(quat, np.array([1.0, 0, 0]), math.pi)
        spec.worldbody.add_camera(name="cam", pos=[0, 0, 0], quat=quat, fovy=vertical_fov_deg(CAM.f_px, CAM.height_px))
        model = spec.compile()
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        images.append(render(model, data))
    return images


def test_camera_calibration_recovers_the_intrinsics(tmp_path, capsys):
    images = board_views(tmp_path)
    result = calibrate_camera(images, CHESSBOARD)
    K = result.intrinsics.K
    assert result.views >= 9 and result.rms_px < 0.3
    assert K[0, 0] == pytest.approx(CAM.f_px, rel=0.005) and K[1, 1] == pytest.approx(CAM.f_px, rel=0.005)
    assert K[0, 2] == pytest.approx(CAM.u0_px, rel=0.005) and K[1, 2] == pytest.approx(CAM.v0_px, rel=0.005)
    folder = write_views(tmp_path / "views", images)
    assert main(["calibrate", "camera", str(folder), "--board", "9x6", "--square", "0.025", "--out", str(tmp_path / "cam.yaml")]) == 0
    assert "RMS reprojection error" in capsys.readouterr().out
    loaded = load_intrinsics(tmp_path / "cam.yaml")
    assert loaded.K[0, 0] == pytest.approx(CAM.f_px, rel=0.005) and (loaded.width_px, loaded.height_px) == (640, 480)


def test_a_charuco_board_seen_in_part_calibrates_the_camera(tmp_path, capsys):
    images = board_views(tmp_path, CHARUCO, n=12, seed=3, partial=True)
    seen = [find_corners(image, CHARUCO) for image in images]
    total = CHARUCO.charuco().getChessboardCorners().shape[0]
    assert all(s is not None for s in seen) and max(len(s[0]) for s in seen) < total  # no view shows it whole
    whole = Board("chessboard", CHARUCO.cols - 1, CHARUCO.rows - 1, CHARUCO.square_m)
    assert all(find_corners(image, whole) is None for image in images)  # a chessboard detector gets nothing
    result = calibrate_camera(images, CHARUCO)
    K = result.intrinsics.K
    print(f"\nChArUco, part of the board in each view ({min(len(s[0]) for s in seen)}-{max(len(s[0]) for s in seen)} "
          f"of {total} corners): {result.views} views, RMS {result.rms_px:.3f} px, f {K[0, 0]:.2f} px")
    assert result.views >= 9 and result.rms_px < 0.5
    assert K[0, 0] == pytest.approx(CAM.f_px, rel=0.01) and K[1, 1] == pytest.approx(CAM.f_px, rel=0.01)
    assert K[0, 2] == pytest.approx(CAM.u0_px, abs=4.0) and K[1, 2] == pytest.approx(CAM.v0_px, abs=4.0)
    folder = write_views(tmp_path / "views", images)
    assert main(["calibrate", "camera", str(folder), "--charuco", "10x7", "--square", "0.025", "--marker", "0.018",
                 "--out", str(tmp_path / "cam.yaml")]) == 0
    assert load_intrinsics(tmp_path / "cam.yaml").K[0, 0] == pytest.approx(CAM.f_px, rel=0.01)
    assert main(["calibrate", "camera", str(folder), "--charuco", "10x7", "--marker", "0.03"]) == 2  # larger than a square
    assert "--charuco" in capsys.readouterr().err


@pytest.mark.parametrize("board", [CHESSBOARD, CHARUCO], ids=["chessboard", "charuco"])
def test_hand_eye_calibration_recovers_a_known_transform(jaka, tmp_path, capsys, board):
    cfg = from_dict({"hand_eye": {"xyz_m": [0.012, -0.018, 0.075], "rpy_rad": [0.03, -0.04, 0.06]}})
    T_ee_cam = T_from_xyz_rpy(cfg.hand_eye.xyz_m, cfg.hand_eye.rpy_rad)
    q0 = np.deg2rad(PAPER_START_Q_DEG)
    spec, _ = build_scene(jaka.urdf_path, jaka.ee_frame, cfg, SceneLayout(apples=(), trunk_xy_m=(3.0, 3.0)))
    T_world_cam0 = jaka.T_base_ee(q0) @ T_ee_cam
    add_board(spec, T_world_cam0 @ make_T(rot_x(math.pi), [0.0, 0.0, 0.35]), board, tmp_path)
    spec.visual.quality.offsamples = 8
    model = spec.compile()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    poses, images, entries = [], [], []
    for k in range(24):
        q = q0 + rng.uniform(-1.0, 1.0, 6) * [0.05, 0.05, 0.05, 0.25, 0.25, 0.3]  # rotate the camera a lot
        data.qpos[:6] = q
        mujoco.mj_forward(model, data)
        images.append(render(model, data))
        poses.append(jaka.T_base_ee(q))
        entries.append({"image": f"pose{k:02d}.png", "q_rad": q.tolist()})
    intrinsics = Intrinsics(np.array([[CAM.f_px, 0, CAM.u0_px], [0, CAM.f_px, CAM.v0_px], [0, 0, 1.0]]), np.zeros(5), 640, 480)
    result = calibrate_hand_eye(poses, images, intrinsics, board)
    dt_mm, dr_deg = hand_eye_error(result.T_ee_cam, T_ee_cam)
    print(f"\nhand-eye: {result.views} views, error {dt_mm:.3f} mm, {dr_deg:.3f} deg; board spread {result.translation_residual_mm:.3f} mm")
    assert result.views >= 8 and dt_mm <= 1.0 and dr_deg <= 0.5
    assert result.translation_residual_mm < 2.0
    folder = tmp_path / "poses"
    folder.mkdir()
    for entry, image in zip(entries, images):
        cv2.imwrite(str(folder / entry["image"]), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    (tmp_path / "poses.json").write_text(json.dumps(entries))
    save_intrinsics(tmp_path / "cam.yaml", intrinsics)
    target = ["--board", "9x6"] if board.kind == "chessboard" else ["--charuco", "10x7", "--marker", "0.018"]
    assert main(["calibrate", "hand-eye", str(folder), "--intrinsics", str(tmp_path / "cam.yaml"), "--poses",
                 str(tmp_path / "poses.json"), "--out", str(tmp_path / "hand_eye.toml"), *target]) == 0
    assert "T_ee_cam" in capsys.readouterr().out
    from fruitservo.config import load_config

    loaded = load_config(tmp_path / "hand_eye.toml").hand_eye
    assert np.allclose(loaded.xyz_m, cfg.hand_eye.xyz_m, atol=1e-3)


def test_opencv_camera_reads_a_video_and_undistorts(tmp_path):
    K = np.array([[CAM.f_px, 0, CAM.u0_px], [0, CAM.f_px, CAM.v0_px], [0, 0, 1.0]])
    dist = np.array([-0.2, 0.05, 0.0, 0.0, 0.0])
    point = np.array([[0.15, -0.1, 0.5]])
    distorted, _ = cv2.projectPoints(point, np.zeros(3), np.zeros(3), K, dist)
    u, v = distorted.reshape(2)
    frame = np.zeros((480, 640, 3), np.uint8)
    cv2.circle(frame, (int(round(u)), int(round(v))), 4, (255, 255, 255), -1)
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25, (640, 480))
    for _ in range(5):
        writer.write(frame)
    writer.release()
    save_intrinsics(tmp_path / "cam.yaml", Intrinsics(K, dist, 640, 480))
    camera = OpenCVCamera(str(path), load_intrinsics(tmp_path / "cam.yaml"))
    frames = [camera.read() for _ in range(6)]
    camera.close()
    assert all(f is not None for f in frames[:5]) and frames[5] is None
    assert frames[0].stamp_s < frames[4].stamp_s
    ys, xs = np.nonzero(frames[0].rgb[..., 0] > 128)
    expected = K @ (point[0] / point[0, 2])
    assert abs(xs.mean() - expected[0]) < 1.0 and abs(ys.mean() - expected[1]) < 1.0
    assert load_intrinsics(tmp_path / "cam.yaml").camera_params().f_px == pytest.approx(CAM.f_px)


def test_missing_or_broken_calibration_files_are_refused(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_intrinsics(tmp_path / "none.yaml")
    (tmp_path / "bad.yaml").write_text("%YAML:1.0\n---\nimage_width: 640\n")
    with pytest.raises(ValueError, match="camera_matrix"):
        load_intrinsics(tmp_path / "bad.yaml")
    with pytest.raises(OSError):
        OpenCVCamera(str(tmp_path / "nothing.mp4"))
