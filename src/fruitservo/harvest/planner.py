"""Collision-free joint paths for the harvest's free moves: the straight joint path when it is clear, else
OMPL's RRT-Connect in joint space, its path shortened by OMPL's simplifier.

The search's budget is a number of pose checks, not a time: a time budget makes the harvest's outcome
depend on the machine and its load (``docs/harvest.md`` has the run that showed it); a budget of work plans
alike everywhere.

A path is a list of joint-space waypoints; the moves between them run along straight joint-space
lines (phase-synchronized, ``control.reposition.plan_joint_move``), so the segments checked here are
the segments driven. A pose is valid when it is inside the joint limits less a margin and the arm
and gripper touch nothing (``HarvestSim.path_collision``: branches, trunk, bin, other apples).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from fruitservo.geometry import Array

PLANNER_SEED = 2026
CHECK_STEP_RAD = 0.01  # straight segments are checked at least this finely (largest joint change per check)


def segment_clear(q_a: Array, q_b: Array, valid: Callable[[Array], bool]) -> bool:
    """Whether every pose on the straight joint path from ``q_a`` to ``q_b`` is valid (checked every CHECK_STEP_RAD)."""
    n = max(1, math.ceil(float(np.max(np.abs(q_b - q_a))) / CHECK_STEP_RAD))
    return all(valid(q_a + (q_b - q_a) * (k / n)) for k in range(1, n + 1))


ou.setLogLevel(ou.LogLevel.LOG_ERROR)
# OMPL seeds every planner from one generator per process, seeded once: the plans of a process repeat when
# its harvests run in the same order (a campaign runs each tree in a process of its own)
ou.RNG.setSeed(PLANNER_SEED)


def plan_path(q_from: Array, q_to: Array, valid: Callable[[Array], bool], lo: Array, hi: Array,
              checks: int) -> list[Array] | None:
    """Waypoints after ``q_from`` ending at ``q_to`` whose straight segments are all valid, or None: the straight
    path if it is clear, else RRT-Connect's within ``checks`` pose checks of its search, simplified."""
    q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
    if not valid(q_to):
        return None
    if segment_clear(q_from, q_to, valid):
        return [q_to]
    n = q_from.size
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(min(lo[i], q_from[i])))
        bounds.setHigh(i, float(max(hi[i], q_from[i])))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    spent = 0

    def checked(state: ob.State) -> bool:
        nonlocal spent
        spent += 1
        return bool(valid(np.array([state[i] for i in range(n)])))

    setup.setStateValidityChecker(checked)
    info = setup.getSpaceInformation()
    info.setStateValidityCheckingResolution(CHECK_STEP_RAD / max(space.getMaximumExtent(), 1e-9))
    start, goal = space.allocState(), space.allocState()
    for i in range(n):
        start[i], goal[i] = float(q_from[i]), float(q_to[i])
    setup.setStartAndGoalStates(start, goal)
    setup.setPlanner(og.RRTConnect(info))
    if not setup.solve(ob.PlannerTerminationCondition(lambda: spent >= checks)) or not setup.haveExactSolutionPath():
        return None
    setup.simplifySolution()
    path = setup.getSolutionPath()
    waypoints = [np.array([path.getState(k)[i] for i in range(n)]) for k in range(1, path.getStateCount())]
    waypoints[-1] = q_to
    # the simplifier's segments are checked at OMPL's resolution; check them again at ours
    points = [q_from, *waypoints]
    if not all(segment_clear(a, b, valid) for a, b in zip(points[:-1], points[1:])):
        return None
    return waypoints
