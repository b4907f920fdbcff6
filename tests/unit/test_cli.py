"""The demo and bench commands run end to end."""

import json

from fruitservo.cli import main


def test_demo_json_reports_the_pick(capsys):
    assert main(["demo", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "reached" and out["method"] == "continuous"
    assert out["error_mm"] < 1.5 and 2.3 < out["motion_time_s"] < 2.9


def test_demo_plot_writes_a_png(tmp_path, capsys):
    path = tmp_path / "demo.png"
    assert main(["demo", "--method", "traditional", "--plot", str(path)]) == 0
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "motion time" in capsys.readouterr().out


def test_bench_prints_step_figures(capsys):
    assert main(["bench", "--repeats", "1"]) == 0
    out = capsys.readouterr().out
    assert "Servo.step: median" in out and "trials/s" in out and "faster than real time" in out


def test_cli_scenarios_are_the_simulators():
    from fruitservo.cli import SCENARIOS
    from fruitservo.sim.scenarios import SIM_SCENARIOS

    assert SCENARIOS == SIM_SCENARIOS
