"""The fault table through the ROS 2 node's own callbacks (messages from rendered MuJoCo picks)."""

import pytest

pytest.importorskip("rclpy", reason="the ROS 2 suite runs in the .venv-ros environment (scripts/test)")

from fruitservo.experiments.faults import FAULTS, passed, run_fault_table  # noqa: E402


def test_every_fault_through_the_node_ends_at_rest_inside_the_limits_with_its_reason():
    rows = run_fault_table("ros2", 1, workers=1)
    assert sum(r["engaged"] for r in rows) == len(FAULTS)
    failed = [r for r in rows if not passed(r)]
    assert not failed, failed[:3]


@pytest.mark.slow
def test_fault_table_through_the_node_300_trials_per_fault():
    rows = run_fault_table("ros2", 300, workers=2)
    assert all(passed(r) for r in rows)
