"""Campaigns: identical tables on one process, several and a real Dask cluster; kill and resume."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fruitservo.experiments.campaign import CampaignSpec, read_table, run_campaign, trial_seed

SPEC = CampaignSpec("disturbed", "continuous", 20, seed=7, engine="point")


def _table(path: Path) -> str:
    return (path / "trials.csv").read_text()


def test_one_process_two_processes_and_dask_give_the_same_table(tmp_path):
    from distributed import LocalCluster

    run_campaign(SPEC, tmp_path / "one", workers=1, progress=False)
    run_campaign(SPEC, tmp_path / "two", workers=2, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        run_campaign(SPEC, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    assert _table(tmp_path / "one") == _table(tmp_path / "two") == _table(tmp_path / "dask")
    rows = read_table(tmp_path / "one" / "trials.csv")
    assert [int(r["trial"]) for r in rows] == list(range(20))
    assert [int(r["seed"]) for r in rows] == [trial_seed(7, i) for i in range(20)]
    assert len({r["push0_force_n"] for r in rows}) == 20  # every trial drew its own disturbance


def test_a_killed_campaign_resumes_with_every_trial_exactly_once(tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "fruitservo.cli", "campaign", "--scenario", "paper-nonsingular", "--trials", "120",
           "--seed", "3", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(read_table(out / "trials.csv")) < 30:
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    interrupted = len(read_table(out / "trials.csv"))
    assert 30 <= interrupted < 120
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rows = read_table(out / "trials.csv")
    assert sorted(int(r["trial"]) for r in rows) == list(range(120))
    reference = run_campaign(CampaignSpec("paper-nonsingular", "continuous", 120, seed=3), tmp_path / "ref",
                             workers=2, progress=False)
    assert _table(out) == _table(tmp_path / "ref")
    assert reference.summary["trials"] == 120


def test_a_folder_of_another_campaign_is_refused(tmp_path):
    run_campaign(CampaignSpec("paper-nonsingular", "continuous", 2), tmp_path, progress=False)
    with pytest.raises(ValueError, match="different campaign"):
        run_campaign(CampaignSpec("paper-nonsingular", "traditional", 2), tmp_path, progress=False)


def test_a_longer_campaign_extends_a_finished_one(tmp_path):
    run_campaign(CampaignSpec("paper-nonsingular", "continuous", 5), tmp_path, progress=False)
    result = run_campaign(CampaignSpec("paper-nonsingular", "continuous", 8), tmp_path, progress=False)
    assert result.summary["trials_run_now"] == 3 and len(result.rows) == 8
