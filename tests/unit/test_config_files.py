"""Hundreds of malformed config files through the CLI: each refused with the key and the reason, none with a traceback."""

from __future__ import annotations

import dataclasses
import random

import pytest

from fruitservo.cli import main
from fruitservo.config import FruitservoConfig

DEFAULTS = FruitservoConfig()
KEYS = [(section.name, f.name, f.default) for section in dataclasses.fields(DEFAULTS)
        for f in dataclasses.fields(getattr(DEFAULTS, section.name))]

# Values of the right TOML type but without sense: each must be refused, naming this key.
SENSELESS = [
    ("control", "z_star_m", "0.03", "control.z_star_m"),                 # goal inside the fruit
    ("control", "z_star_m", "0.047", "control.z_star_m"),                # goal on the fruit's surface
    ("control", "z_star_m", "1.5", "control.z_star_m"),                  # laser range at the goal beyond laser_max_m
    ("depth", "laser_timeout_s", "0.01", "depth.laser_timeout_s"),       # shorter than one period
    ("limits", "lost_timeout_s", "0.039", "limits.lost_timeout_s"),
    ("limits", "max_duration_s", "0.02", "limits.max_duration_s"),
    ("perception", "h_low_max", "170", "perception.h_low_max"),          # crossed red hue bands
    ("perception", "h_low_max", "165", "perception.h_low_max"),
    ("perception", "model", '"/nonexistent/model.onnx"', "perception.model"),
    ("perception", "model", '"."', "perception.model"),                  # a folder, not a file
    ("perception", "yolo_input_px", "7", "perception.yolo_input_px"),
    ("perception", "yolo_input_px", "330", "perception.yolo_input_px"),
    ("depth", "laser_offset_m", "[0.05, 0.0]", "depth.laser_offset_m"),   # beam outside a centred fruit
    ("camera", "u0_px", "640.0", "camera.u0_px"),
    ("control", "delta_m_px", "50.0", "control.delta_m_px"),
    ("depth", "laser_min_m", "2.0", "depth.laser_min_m"),
]

HOSTILE_VALUES = ['"text"', "nan", "inf", "-inf", "-1", "-1.0e9", "1e400", str(10**30), str(10**400), "true",
                  "[]", "[1, 2, 3, 4, 5]", '["a", "b"]', "[[1.0], [2.0]]", "{ a = 1 }", "1979-05-27T07:32:00Z",
                  "0", "99999999", "-0.0"]


def _bad_type_cases(rng: random.Random, n: int) -> list[tuple[str, str]]:
    """(file text, key that must be named) for values of a wrong type or outside every range."""
    cases = []
    while len(cases) < n:
        section, key, default = rng.choice(KEYS)
        value = rng.choice(HOSTILE_VALUES)
        text = f"[{section}]\n{key} = {value}\n"
        if _accepted_in_principle(default, value):
            continue
        cases.append((text, f"{section}.{key}"))
    return cases


def _accepted_in_principle(default: object, value: str) -> bool:
    """Values that can be legitimate for some keys (0 for a gain, -0.0 or 99999999 for a wide range): skip them."""
    if isinstance(default, bool):
        return value == "true"
    if isinstance(default, str):
        return False  # every text key is an enumeration or an existing file
    return value in ("0", "-0.0", "99999999", "-1", "-1.0e9", str(10**30))


BROKEN_FILES = [
    b"[control\nkp = 1",                         # not TOML
    b"[control]\nkp = [0.85, 0.82,",             # cut short
    b"\xff\xfe[control]\n",                      # not UTF-8
    b"\x00\x00\x00\x00",                         # NUL bytes
    b"[control]\nperiod_s = " + b"[" * 5000 + b"]" * 5000,  # nested beyond any sense
    b"[control]\nstall_cycles = " + b"9" * 5000,             # more digits than Python converts
    b"control = 3\n",                            # a section that is not a table
    b"[optics]\nzoom = 2\n",                     # unknown section
    b"[control]\ngain = 1.0\n",                  # unknown key
    b"[control]\n[control]\n",                   # duplicate table
]


def _run_cli(path, capsys) -> tuple[int, str]:
    rc = main(["config", "show", "--config", str(path)])
    captured = capsys.readouterr()
    return rc, captured.err


def test_two_hundred_malformed_files_are_refused_by_name_without_traceback(tmp_path, capsys):
    rng = random.Random(7)
    cases = [(f"[{s}]\n{k} = {v}\n", key) for s, k, v, key in SENSELESS]
    cases += _bad_type_cases(rng, 200)
    refused = 0
    for i, (text, key) in enumerate(cases):
        path = tmp_path / f"c{i}.toml"
        path.write_text(text)
        rc, err = _run_cli(path, capsys)
        assert rc == 2, f"accepted silently: {text!r}"
        assert "Traceback" not in err and err.startswith(f"fruitservo: config {key} = "), (text, err)
        assert "is not allowed: " in err and len(err) < 600
        refused += 1
    assert refused >= 200


@pytest.mark.parametrize("content", BROKEN_FILES, ids=range(len(BROKEN_FILES)))
def test_broken_files_are_refused_with_a_reason(tmp_path, capsys, content):
    path = tmp_path / "broken.toml"
    path.write_bytes(content)
    rc, err = _run_cli(path, capsys)
    assert rc == 2 and err.startswith("fruitservo: config ") and "Traceback" not in err


def test_missing_and_unreadable_paths_are_refused(tmp_path, capsys):
    for path in (tmp_path / "missing.toml", tmp_path):
        rc, err = _run_cli(path, capsys)
        assert rc == 2 and str(path) in err and "readable file" in err


def test_the_refused_goal_inside_the_fruit_used_to_report_success_inside_the_apple(tmp_path, capsys):
    path = tmp_path / "inside.toml"
    path.write_text("[control]\nz_star_m = 0.03\n")
    assert main(["demo", "--config", str(path)]) == 2
    assert "a goal outside the fruit" in capsys.readouterr().err
