"""Arm models (URDF, Pinocchio kinematics) and the reachability decision."""

DEFAULT_ARM = "jaka_zu3"  # the paper's arm: what every command and experiment uses unless told otherwise
