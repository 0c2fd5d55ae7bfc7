"""Frame times relative to closest approach.

* ``linear``: equally spaced over [-D/2, D/2] (a single frame sits at CA).
* ``sinh``: ``t = (D/2) sinh(k u) / sinh(k)`` for ``u`` equally spaced in
  [-1, 1], with ``cosh(k) = slowmotion_factor``: frames near CA are
  ``slowmotion_factor`` times denser than at the ends (the predecessor's
  mode 2, with its factor given this meaning explicitly).
* ``list``: the user's times.
"""

from __future__ import annotations

import math

import numpy as np


def frame_times(mode: str, duration_s: float, frames: int, slowmotion_factor: float = 10.0,
                times_s: list[float] | None = None) -> np.ndarray:
    """Times from closest approach [s, TDB], float64, sorted ascending.

    Raises
    ------
    ValueError
        For ``frames < 1``, ``duration_s <= 0`` or a bad explicit list.
    """
    if frames < 1:
        raise ValueError(f"frames = {frames}: expected >= 1")
    if mode == "list":
        if times_s is None or len(times_s) != frames:
            raise ValueError("sampling.times: expected one time per frame")
        return np.sort(np.asarray(times_s, dtype=np.float64))
    if not duration_s > 0:
        raise ValueError(f"duration = {duration_s} s: expected > 0")
    if frames == 1:
        return np.zeros(1)
    u = np.linspace(-1.0, 1.0, frames)
    if mode == "linear":
        return 0.5 * duration_s * u
    if mode == "sinh":
        k = math.acosh(max(slowmotion_factor, 1.0 + 1e-12))
        return 0.5 * duration_s * np.sinh(k * u) / math.sinh(k)
    raise ValueError(f"unknown sampling mode {mode!r}")
