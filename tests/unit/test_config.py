"""Parameters: paper defaults, TOML overrides, refusals that name key, value and range."""

import os
import subprocess
import sys

import pytest

from fruitservo.cli import main
from fruitservo.config import ConfigError, FruitservoConfig, from_dict, load_config, read_overrides


def test_defaults_are_the_papers():
    cfg = FruitservoConfig()
    assert cfg.control.period_s == 0.04
    assert cfg.control.kp == (0.85, 0.82, 0.0) and cfg.control.kd == (0.05, 0.05, 0.0)
    assert cfg.camera.f_px == 437.8666 and (cfg.camera.width_px, cfg.camera.height_px) == (640, 480)
    assert cfg.depth.fruit_radius_m == 0.047
    assert (cfg.control.delta_n_px, cfg.control.delta_m_px) == (40.0, 15.0)
    assert cfg.control.approach_gain == 25.0 and cfg.control.z_star_m == 0.060
    assert (cfg.singularity.lambda0, cfg.singularity.w0) == (0.25, 0.30)
    assert cfg.singularity.jacobian_length_unit == "mm"


def test_toml_overrides_any_value(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[control]\nmethod = "traditional"\nkp = [1, 1, 0]\n[limits]\njoint_accel_rad_s2 = 3\n')
    cfg = load_config(path)
    assert cfg.control.method == "traditional"
    assert cfg.control.kp == (1.0, 1.0, 0.0) and isinstance(cfg.control.kp[0], float)
    assert cfg.limits.joint_accel_rad_s2 == 3.0
    assert cfg.control.kd == (0.05, 0.05, 0.0)


def test_overrides_from_a_pipe_are_read_once_and_kept():
    """A campaign's --config may be a pipe (bash's <(...)), which gives its contents to one read only: the overrides
    are read once, checked and kept (read twice, the second read found nothing and the defaults ran silently)."""
    read_end, write_end = os.pipe()
    os.write(write_end, b"[fast]\nspeed_m_s = 0.2\n")
    os.close(write_end)
    try:
        assert read_overrides(f"/dev/fd/{read_end}") == {"fast": {"speed_m_s": 0.2}}
    finally:
        os.close(read_end)


@pytest.mark.parametrize(
    ("data", "key", "value", "allowed"),
    [
        ({"control": {"kp": [-0.85, 0.82, 0]}}, "control.kp", -0.85, "[0, inf]"),
        ({"control": {"delta_m_px": 40.0}}, "control.delta_m_px", 40.0, "smaller than delta_n_px"),
        ({"control": {"gain": 1.0}}, "control.gain", 1.0, "a key among"),
        ({"control": {"period_s": "fast"}}, "control.period_s", "fast", "[0.001, 1]"),
        ({"control": {"method": "magic"}}, "control.method", "magic", "continuous"),
        ({"control": {"kd": [0.05, 0.05]}}, "control.kd", (0.05, 0.05), "a list of 3 numbers"),
        ({"singularity": {"jacobian_length_unit": "cm"}}, "singularity.jacobian_length_unit", "cm", "'mm' or 'm'"),
        ({"limits": {"joint_accel_rad_s2": 0}}, "limits.joint_accel_rad_s2", 0.0, "(0, inf]"),
        ({"control": {"stall_cycles": 2.5}}, "control.stall_cycles", 2.5, "an integer"),
        ({"control": {"z_star_m": float("nan")}}, "control.z_star_m", float("nan"), "finite"),
        ({"optics": {}}, "optics", {}, "a section among"),
        ({"control": {"steady_window_s": 0.1}}, "control.steady_window_s", 0.1, "at least 5 periods, 0.2 s"),
    ],
)
def test_bad_values_are_refused_with_key_value_and_range(data, key, value, allowed):
    with pytest.raises(ConfigError) as info:
        from_dict(data)
    assert info.value.key == key
    assert key in str(info.value) and allowed in str(info.value)
    if value == value:  # NaN never equals itself
        assert info.value.value == value


def test_direct_construction_is_validated_too():
    from fruitservo.config import DepthParams

    with pytest.raises(ConfigError, match="depth.fruit_radius_m"):
        DepthParams(fruit_radius_m=-0.01)


def test_config_show_prints_resolved_values(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text("[control]\napproach_gain = 30.0\n")
    assert main(["config", "show", "--config", str(path)]) == 0
    out = capsys.readouterr().out
    assert "control.approach_gain" in out and "30.0" in out and "camera.f_px" in out


def test_config_show_toml_round_trips(tmp_path, capsys):
    assert main(["config", "show", "--toml"]) == 0
    path = tmp_path / "all.toml"
    path.write_text(capsys.readouterr().out)
    assert load_config(path) == FruitservoConfig()


def test_bad_file_exits_2_with_the_key():
    proc = subprocess.run(
        [sys.executable, "-m", "fruitservo.cli", "config", "show", "--config", "/nonexistent.toml"],
        capture_output=True, text=True,
    )
    assert proc.returncode == 2 and "nonexistent" in proc.stderr
