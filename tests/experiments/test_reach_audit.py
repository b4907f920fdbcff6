"""The outcome audit: a campaign table graded against an independent search of each true fruit's goal."""

import math

from fruitservo.config import FruitservoConfig
from fruitservo.experiments.campaign import trial_seed
from fruitservo.experiments.reach_audit import audit_outcomes
from fruitservo.robot import DEFAULT_ARM
from fruitservo.robot.arm import load_arm
from fruitservo.robot.reach import goal_pose
from fruitservo.sim.scenarios import point_scenario

IN_REACH, OUT_OF_REACH = 1, 17  # `wide` trials (campaign seed 0) whose true goal the servo's own search finds / does not


def _row(trial: int, status: str, error_mm: float) -> dict:
    return {"trial": trial, "seed": trial_seed(0, trial), "scenario": "wide", "status": status, "error_mm": error_mm}


def test_the_outcome_audit_counts_a_failed_pick_by_whether_its_true_goal_exists_not_by_its_status():
    arm, cfg = load_arm(DEFAULT_ARM), FruitservoConfig()
    lim = cfg.limits
    for trial, expected in ((IN_REACH, True), (OUT_OF_REACH, False)):  # the other search's verdict, Gauss-Newton
        scenario = point_scenario("wide", arm, cfg, trial_seed(0, trial), randomize=True)
        reach = goal_pose(arm, cfg.hand_eye.T_ee_cam, scenario.q0_rad, scenario.fruit_world_m, cfg.control.z_star_m,
                          lim.reach_margin_rad, cfg.reach_drift_rad, lim.reach_min_sigma, cfg.singularity.length_scale)
        assert reach.reachable is expected and not reach.elsewhere
    rows = [_row(0, "reached", 1.2), _row(IN_REACH, "blocked", math.nan), _row(2, "reached", 3.4),
            _row(OUT_OF_REACH, "limit", 80.0)]
    result = audit_outcomes(rows, arm, cfg)
    assert result.picks == 4
    assert result.failed_reachable == ((IN_REACH, "blocked"),)    # counted against the servo, blocked or not
    assert result.failed_out_of_reach == ((OUT_OF_REACH, "limit"),)  # not counted, whatever its status says
    assert (result.reachable, result.reached_under_3mm) == (3, 1)  # a pick reached 3.4 mm off is reachable, not a hit
    assert result.share_reached_under_3mm == 1 / 3

    through = _row(IN_REACH, "reached", 0.4) | {"link_in_fruit": "link2"}  # the upper arm through the fruit on the way
    assert audit_outcomes([through], arm, cfg).failed_reachable == ((IN_REACH, "reached with a link through the fruit"),)
    assert audit_outcomes([through | {"link_in_fruit": ""}], arm, cfg).reached_under_3mm == 1


def test_reach_audit_outcomes_prints_the_graded_campaign(tmp_path, capsys):
    from fruitservo.cli import main
    from fruitservo.experiments.campaign import CampaignSpec, read_table, run_campaign

    run_campaign(CampaignSpec("wide", "continuous", 3), tmp_path, workers=1, progress=False)
    rows = read_table(tmp_path / "trials.csv")
    hits = sum(r["status"] == "reached" and float(r["error_mm"]) < 3.0 for r in rows)
    assert main(["reach-audit", str(tmp_path), "--outcomes"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("3 picks;") and f"of those reached under 3 mm: {hits} (" in out


def test_reach_audit_refuses_a_tree_campaign_by_name(tmp_path, capsys):
    import json

    from fruitservo.cli import main

    (tmp_path / "campaign.json").write_text(json.dumps({"scenario": "tree", "config": {}}))
    assert main(["reach-audit", str(tmp_path), "--outcomes"]) == 2
    assert "is a tree campaign" in capsys.readouterr().err
