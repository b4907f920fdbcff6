"""``fruitservo campaign --scenario tree``: a trial is one whole seeded tree, harvested in MuJoCo."""

import csv
import json

import pytest

from fruitservo.cli import main
from fruitservo.experiments.campaign import CampaignSpec, read_table, run_campaign, trial_seed
from fruitservo.harvest.sequence import Outcome

SEED = 4  # its first tree has 6 apples, the fewest a tree has


def test_a_tree_campaign_accounts_for_every_apple_and_resumes(tmp_path):
    spec = CampaignSpec("tree", "fast", 1, seed=SEED, engine="mujoco")
    result = run_campaign(spec, tmp_path, workers=1, progress=False)
    (row,) = read_table(result.table_path)
    assert int(row["seed"]) == trial_seed(SEED, 0)
    counts = {o: int(row[f"outcome_{o.value.replace(' ', '_')}"]) for o in Outcome}
    assert sum(counts.values()) == int(row["apples"]) == 6
    # the tree's own run folder: one row per apple, its outcomes those the campaign's row counts
    with (tmp_path / "trees" / f"tree-seed{row['seed']}" / "apples.csv").open() as fh:
        apples = list(csv.DictReader(fh))
    assert len(apples) == 6
    assert {o: sum(a["outcome"] == o.value for a in apples) for o in Outcome} == counts
    cycles = [float(c) for c in row["picked_cycles_s"].split()]
    assert len(cycles) == counts[Outcome.PICKED]
    assert sorted(cycles) == sorted(float(a["cycle_s"]) for a in apples if a["outcome"] == "picked")
    s = result.summary
    assert s["trees"] == 1 and s["apples"] == 6 and s["outcomes"]["grasp missed"] == counts[Outcome.GRASP_MISSED]
    assert s["collisions"] == int(row["collisions"]) and s["bruised"] == int(row["bruised"])
    again = run_campaign(spec, tmp_path, workers=1, progress=False)  # a finished campaign runs nothing again
    assert again.summary["trials_run_now"] == 0 and read_table(again.table_path) == [row]
    assert json.loads((tmp_path / "campaign.json").read_text())["config"]["control"]["method"] == "fast"


def test_a_tree_campaign_on_the_point_engine_is_refused_before_writing(tmp_path, capsys):
    with pytest.raises(ValueError, match="--engine mujoco"):
        run_campaign(CampaignSpec("tree", "fast", 1, engine="point"), tmp_path / "c", progress=False)
    assert not (tmp_path / "c").exists()
    assert main(["campaign", "--scenario", "tree", "--trials", "1", "--out", str(tmp_path / "d")]) != 0
    assert "--engine mujoco" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
