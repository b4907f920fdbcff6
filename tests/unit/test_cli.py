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


def test_bench_writes_json_and_prints_each_figure_beside_the_last_recorded_one(capsys, tmp_path):
    history, record = tmp_path / "history.jsonl", tmp_path / "bench.json"
    args = ["bench", "--repeats", "1", "--no-campaign", "--history", str(history)]
    assert main([*args, "--record", "--json", str(record)]) == 0
    first = capsys.readouterr().out
    entry = json.loads(record.read_text())
    assert entry["machine"]["cores"] and entry["commit"] and entry["figures"]["servo_step_median_us"] > 0.0
    assert "mujoco_real_time_factor" in entry["figures"] and "(was" not in first
    assert json.loads(history.read_text().splitlines()[0]) == entry
    assert main(args) == 0
    second = capsys.readouterr().out
    assert "previous: commit" in second and "(was" in second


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


def test_a_campaigns_method_is_its_config_files_unless_the_command_line_names_one(tmp_path, capsys):
    """``--config`` with ``control.method``: the campaign runs that method (the command's default used to replace
    it silently); ``--method`` still wins."""
    config = tmp_path / "fast.toml"
    config.write_text('[control]\nmethod = "fast"\n')
    for extra, method in (([], "fast"), (["--method", "traditional"], "traditional")):
        out = tmp_path / f"c-{method}"
        assert main(["campaign", "--scenario", "paper-nonsingular", "--trials", "1", "--config", str(config),
                     "--out", str(out), *extra]) == 0
        assert json.loads((out / "campaign.json").read_text())["method"] == method
        assert f"with {method} on the point engine" in capsys.readouterr().out


def test_train_detector_export_only_needs_no_dataset(tmp_path, capsys):
    assert main(["train-detector", "--export-only", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "must be the folder of a train-detector run" in err and "DATASET" not in err


def test_train_detector_without_a_dataset_is_a_clear_error(capsys):
    assert main(["train-detector"]) == 2
    assert "a DATASET folder (or --export-only" in capsys.readouterr().err
