"""Campaigns: identical tables on one process, several and a real Dask cluster; kill and resume."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fruitservo.experiments.campaign import CampaignSpec, read_table, run_campaign, run_one, summarize_table, trial_seed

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


def _reference(tmp_path: Path, trials: int = 12) -> tuple[CampaignSpec, str]:
    spec = CampaignSpec("paper-nonsingular", "continuous", trials, seed=5)
    run_campaign(spec, tmp_path / "reference", workers=1, progress=False)
    return spec, _table(tmp_path / "reference")


@pytest.mark.parametrize("damage", ["cut inside the last cell", "NUL-filled tail", "cut inside a middle cell"])
def test_a_torn_table_is_resumed_to_exactly_the_uninterrupted_one(tmp_path, damage):
    spec, reference = _reference(tmp_path)
    out = tmp_path / "torn"
    out.mkdir()
    (out / "campaign.json").write_text((tmp_path / "reference" / "campaign.json").read_text())
    lines = reference.splitlines(keepends=True)
    if damage == "cut inside the last cell":   # the same number of fields, the last value shortened
        torn = "".join(lines[:-1]) + lines[-1][:-4] + "\n"
        assert torn.splitlines()[-1].count(",") == lines[-1].count(",")
    elif damage == "NUL-filled tail":           # what a file system leaves after a crash
        torn = "".join(lines[:-1]) + "\0" * len(lines[-1])
    else:                                       # any line, not only the last
        cells = lines[5].split(",")
        cells[3] = cells[3][:-2]
        torn = "".join(lines[:5]) + ",".join(cells) + "".join(lines[6:])
    (out / "trials.csv").write_text(torn)
    result = run_campaign(spec, out, workers=1, progress=False)
    assert result.summary["trials_run_now"] == 1 and len(result.summary["rows_dropped"]) == 1
    assert _table(out) == reference


def test_a_table_without_its_record_is_refused(tmp_path):
    spec, reference = _reference(tmp_path)
    out = tmp_path / "foreign"
    out.mkdir()
    (out / "trials.csv").write_text(reference)
    with pytest.raises(ValueError, match="without its campaign.json"):
        run_campaign(spec, out, workers=1, progress=False)
    assert (out / "trials.csv").read_text() == reference  # nothing lost


def test_another_campaigns_table_under_this_record_is_refused(tmp_path):
    spec, _ = _reference(tmp_path)
    other = CampaignSpec("paper-nonsingular", "continuous", 12, seed=6)
    run_campaign(other, tmp_path / "other", workers=1, progress=False)
    out = tmp_path / "mixed"
    out.mkdir()
    (out / "campaign.json").write_text((tmp_path / "reference" / "campaign.json").read_text())
    (out / "trials.csv").write_text(_table(tmp_path / "other"))
    with pytest.raises(ValueError, match="another campaign's table"):
        run_campaign(spec, out, workers=1, progress=False)


def test_a_shorter_campaign_into_a_longer_folder_is_refused_and_keeps_the_table(tmp_path):
    spec, reference = _reference(tmp_path)
    shorter = CampaignSpec(spec.scenario, spec.method, 5, seed=spec.seed)
    with pytest.raises(ValueError, match="holds a campaign of 12 trials and 5 were asked for"):
        run_campaign(shorter, tmp_path / "reference", workers=1, progress=False)
    assert _table(tmp_path / "reference") == reference
    assert '"trials": 12' in (tmp_path / "reference" / "campaign.json").read_text()


def _descendants(pid: int) -> set[int]:
    found, todo = set(), [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                children = (task / "children").read_text().split()
            except OSError:
                continue
            for child in map(int, children):
                if child not in found:
                    found.add(child)
                    todo.append(child)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads the process tree from /proc (Linux)")
def test_a_sigkilled_two_worker_campaign_leaves_no_process_behind(tmp_path):
    cmd = [sys.executable, "-m", "fruitservo.cli", "campaign", "--scenario", "paper-nonsingular", "--trials", "400",
           "--workers", "2", "--out", str(tmp_path / "c")]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(read_table(tmp_path / "c" / "trials.csv")) < 10:
        time.sleep(0.2)
    children = _descendants(proc.pid)
    assert len(children) >= 3  # two workers and the resource tracker
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(c) for c in children):
        time.sleep(0.1)
    assert not [c for c in children if _alive(c)]


def test_a_camera_that_went_inside_the_fruit_shows_in_the_summary_whatever_its_status():
    """The campaign's summary counts the picks whose camera came nearer the fruit's centre than its true radius, and
    names the trial that came nearest the surface; a pick that ran into the fruit and then stopped is found there. It
    counts the picks in which one of the arm's links went into the fruit as well."""
    spec = CampaignSpec("wide", "continuous", 3, seed=5, engine="point")
    rows = [run_one(spec, k) for k in range(3)]
    clear = summarize_table(rows)["nearest_surface_mm"]
    assert clear["picks_inside_fruit"] == 0 and clear["min"] > 0.0
    rows[1] = rows[1] | {"nearest_mm": rows[1]["fruit_radius_m"] * 1000.0 - 4.0}  # as two picks did before 502dd94
    into = summarize_table(rows)["nearest_surface_mm"]
    assert into["picks_inside_fruit"] == 1 and into["trial_of_min"] == 1 and into["min"] == pytest.approx(-4.0)
    assert summarize_table(rows)["picks_link_in_fruit"] == 0 and all(r["link_in_fruit"] == "" for r in rows)
    rows[2] = rows[2] | {"link_in_fruit": "link2"}  # a link swept through it on the way to a viewing pose
    assert summarize_table(rows)["picks_link_in_fruit"] == 1


def test_a_pick_blocked_after_moving_is_not_counted_as_declared_before_moving():
    """``blocked`` is decided before moving, or after moving once the fruit is measured and its path rehearsed again
    (``limits.measure_at_view``, ``limits.recheck_when_measured``): the summary keeps the two apart by whether the
    arm moved."""
    spec = CampaignSpec("wide", "continuous", 2, seed=5, engine="point")
    rows = [run_one(spec, k) for k in range(2)]
    assert all(float(r["motion_time_s"]) > 0.0 for r in rows)
    rows[0] = rows[0] | {"status": "blocked"}  # blocked after moving
    rows[1] = rows[1] | {"status": "blocked", "motion_time_s": 0.0}  # blocked before moving
    summary = summarize_table(rows)
    assert summary["share_blocked_after_moving"] == 0.5
    assert summary["share_declared"]["blocked"] == 0.5
