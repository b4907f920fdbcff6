"""Method comparison and the paper-experiment report run end to end (small trial counts)."""

import json

from fruitservo.cli import main
from fruitservo.experiments.paper import run_paper_experiments


def test_compare_runs_the_same_seeds_for_every_method(tmp_path, capsys):
    assert main(["compare", "--methods", "continuous,traditional", "--trials", "6", "--workers", "1",
                 "--out", str(tmp_path)]) == 0
    table = json.loads((tmp_path / "compare.json").read_text())
    assert [r["method"] for r in table] == ["continuous", "traditional"]
    assert table[0]["motion_time_median_s"] < table[1]["motion_time_median_s"]
    seeds = [[line.split(",")[1] for line in (tmp_path / m / "trials.csv").read_text().splitlines()[1:]]
             for m in ("continuous", "traditional")]
    assert seeds[0] == seeds[1]
    assert (tmp_path / "compare.png").read_bytes()[:4] == b"\x89PNG"
    assert "| continuous | 6 |" in capsys.readouterr().out


def test_bad_method_list_is_refused(capsys):
    assert main(["compare", "--methods", "continuous,fastest", "--trials", "1"]) == 2
    assert "fastest" in capsys.readouterr().err


def test_paper_report_is_written(tmp_path):
    report = run_paper_experiments(tmp_path, trials=2, workers=2)
    text = report.read_text()
    for needle in ("Table 1", "| traditional |", "| continuous |", "RPY drift", "fig10_variants_vz.png",
                   "| continuous, the servo's defaults |", "defaults (2)"):
        assert needle in text
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["variants"]["continuous"]["motion_time_s"] < results["variants"]["traditional"]["motion_time_s"]
    assert results["singular"]["min_sigma"] < 0.30
    paper_cfg = json.loads((tmp_path / "campaign-disturbed" / "campaign.json").read_text())["config"]
    default_cfg = json.loads((tmp_path / "campaign-disturbed-defaults" / "campaign.json").read_text())["config"]
    assert paper_cfg["depth"]["radius_mode"] == "fixed" and default_cfg["depth"]["radius_mode"] == "estimate"
    assert set(results["defaults"]["table1"]) == {"no disturbance", "with disturbance"}
    assert (tmp_path / "singular" / "fig13_singular_value.png").exists()
