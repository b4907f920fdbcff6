"""Whether the fruit holds still: how far its place, as the recent images saw it, moved across the line of sight.

Near the goal the fruit overfills the image, and the last stretch of the approach dead-reckons its lateral place from
the camera's own motion as if the fruit stood still (the paper's method). A fruit swinging on its stalk (pushed by
a branch, a hand or the wind) moves on meanwhile, and the camera arrives beside it. The servo asks this estimate,
while it still sees the whole fruit, whether to go on into that stretch.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from fruitservo.geometry import Array

MIN_PLACES = 6  # fewer places seen within the window say nothing of the fruit's motion (a quadratic through
# as few follows their noise)


@dataclass(slots=True)
class FruitSteadiness:
    """The fruit's places (base frame, m) seen over the last ``window_s`` seconds."""

    window_s: float
    _places: deque[tuple[float, Array]] = field(default_factory=deque)

    def reset(self) -> None:
        """Forget every place (a new pick, or a view that starts afresh)."""
        self._places.clear()

    def add(self, t_s: float, place_m: Array) -> None:
        """The fruit's centre as the image taken at ``t_s`` places it."""
        self._places.append((t_s, np.array(place_m, dtype=float)))
        while self._places and self._places[0][0] < t_s - self.window_s:
            self._places.popleft()

    def motion_m(self, t_s: float, axis: Array) -> float:
        """How far the fruit moved across ``axis`` (the line of sight, a unit vector) over the window before ``t_s``,
        m: the largest distance between two of its places there, each taken on a least-squares quadratic in time
        through them all (0 with fewer than MIN_PLACES places). Across the line of sight only: along it a place
        carries the depth's own noise. Fitted, not raw: the image's noise (a pixel is some 0.2 mm at 0.1 m) averages
        down, while a steady drift and a swing's turn, which a quadratic follows over a fraction of its period, do
        not."""
        recent = [(t, p) for t, p in self._places if t >= t_s - self.window_s]
        if len(recent) < MIN_PLACES:
            return 0.0
        t = np.array([t for t, _ in recent])
        places = np.array([p for _, p in recent])
        across = places - np.outer(places @ axis, axis)
        basis = np.vander(t - t[-1], 3)  # (t - t_last)^2, t - t_last, 1
        fitted = basis @ np.linalg.solve(basis.T @ basis, basis.T @ across)
        norms = (fitted * fitted).sum(axis=1)
        squared_gaps = norms[:, None] + norms[None, :] - 2.0 * (fitted @ fitted.T)
        return math.sqrt(max(float(squared_gaps.max()), 0.0))
