"""Slow pushes on a fruit or branch, the paper's "pushed slowly by hand" disturbance."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fruitservo.geometry import Array


@dataclass(frozen=True, slots=True)
class Push:
    """A push on ``body``: starts at ``start_s``, lasts ``duration_s``, peaks at ``force_n`` (world, N).

    The force rises and falls as a raised cosine, as a hand would push: no step in force.
    """

    body: str
    start_s: float
    duration_s: float
    force_n: tuple[float, float, float]


def push_force(push: Push, t_s: float) -> Array:
    """The push's force at time ``t_s``, N (zero outside its interval)."""
    phase = (t_s - push.start_s) / push.duration_s
    if not 0.0 <= phase <= 1.0:
        return np.zeros(3)
    return np.array(push.force_n) * 0.5 * (1.0 - math.cos(2.0 * math.pi * phase))


def quasi_static_offset(pushes: tuple[Push, ...], t_s: float, stiffness_n_m: float) -> Array:
    """How far slow pushes hold a sprung fruit off its rest place at ``t_s``, m (force / stiffness)."""
    total = np.zeros(3)
    for push in pushes:
        total += push_force(push, t_s)
    return total / stiffness_n_m
