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


def _cli(*args, blocked: str | None = None):
    """The installed CLI in a fresh interpreter, optionally with one module made unimportable."""
    import subprocess
    import sys

    code = "import sys\n"
    if blocked:
        code += f"sys.modules[{blocked!r}] = None\n"  # what Python does for a module that is not installed
    code += "from fruitservo.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=300)


def test_a_missing_extra_names_the_pip_install_that_brings_it(tmp_path):
    done = _cli("sim", "--out", str(tmp_path / "run"), blocked="cv2")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "pip install 'fruitservo[sim]'" in done.stderr and "cv2" in done.stderr


def test_campaign_of_a_scenario_the_engine_cannot_run_is_refused_before_writing(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["campaign", "--scenario", "orchard", "--trials", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "does not run on the point engine" in err and "--engine mujoco" in err
    assert not out.exists()


def test_train_detector_export_only_needs_no_dataset(tmp_path, capsys):
    assert main(["train-detector", "--export-only", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "must be the folder of a train-detector run" in err and "DATASET" not in err


def test_train_detector_without_a_dataset_is_a_clear_error(capsys):
    assert main(["train-detector"]) == 2
    assert "a DATASET folder (or --export-only" in capsys.readouterr().err
