"""Checks of everything ``Servo.step`` is handed, before any of it reaches a law (ruckig's ``validate_input``).

Each check returns the clean value, or ``None`` with the reason it was refused. Nothing here
raises on any input: a string, a complex number, an array of the wrong shape or a huge value
is refused with a reason, and the servo slows down and stops on it.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from fruitservo.geometry import Array


MIN_RADIUS_PX = 1.0  # a fruit imaged smaller than this is no target to servo to


def real_number(x: object) -> float | None:
    """``x`` as a finite float if it is a real number (int, float or a NumPy real scalar, not a bool), else ``None``."""
    if type(x) is float:  # the common case, without the abstract-class check's cost
        return x if math.isfinite(x) else None
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real):
        return None
    try:
        value = float(x)
    except (OverflowError, ValueError, TypeError):
        return None
    return value if math.isfinite(value) else None


def joint_vector(q: object, n_joints: int) -> tuple[Array | None, str]:
    """Joint angles as a finite float vector of ``n_joints`` entries, or ``None`` and why not."""
    try:
        arr = np.asarray(q)
    except Exception:  # noqa: BLE001 - any object can be handed in; none may crash the servo
        return None, f"joint state of type {type(q).__name__} is not an array"
    if arr.dtype.kind not in "iuf":
        return None, f"joint state of dtype {arr.dtype} is not real numbers"
    if arr.shape != (n_joints,):
        return None, f"joint state of shape {arr.shape}, expected ({n_joints},)"
    out = arr.astype(float)
    if not np.isfinite(out).all():
        return None, "joint state not finite"
    return out, ""


@dataclass(frozen=True, slots=True)
class ObservationCheck:
    """A fruit observation's numbers once checked: centre and radius in px, or the refusal."""

    u_px: float
    v_px: float
    r_px: float
    reason: str = ""
    quality: float = 0.0        # the fit's quality in [0, 1] (0 when it gave none)
    t_s: float = math.nan       # when the image was taken (NaN: unknown, take it as now)

    @property
    def ok(self) -> bool:
        """True when the observation may be used."""
        return not self.reason


def check_observation(obs: object, width_px: int, height_px: int, f_px: float) -> ObservationCheck:
    """The observation's centre and radius if they describe a fruit the camera can see.

    The centre may lie outside the image by up to one image size (a fruit cut by the border has
    its centre's projection beyond it); the radius must be at least ``MIN_RADIUS_PX`` (smaller, a
    fruit is tens of metres away or not there) and below the focal length, since f R / z < f for
    any camera outside the fruit (z > R).
    """
    nan = math.nan
    fields = tuple(real_number(getattr(obs, name, None)) for name in ("u_px", "v_px", "r_px"))
    u, v, r = fields
    if u is None or v is None or r is None:
        return ObservationCheck(nan, nan, nan, "observation centre or radius not a finite number")
    if not (-width_px <= u <= 2 * width_px and -height_px <= v <= 2 * height_px):
        return ObservationCheck(nan, nan, nan, f"observation centre ({u:.4g}, {v:.4g}) px far outside the image")
    if not MIN_RADIUS_PX <= r < f_px:
        return ObservationCheck(nan, nan, nan, f"observation radius {r:.4g} px not in [{MIN_RADIUS_PX:g}, f = {f_px:g}) px")
    quality = real_number(getattr(obs, "quality", None))
    t_image = real_number(getattr(obs, "t_s", None))
    return ObservationCheck(u, v, r, "", 0.0 if quality is None else min(1.0, max(0.0, quality)),
                            nan if t_image is None else t_image)
