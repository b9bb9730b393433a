"""Target-velocity schedules of VibroBot episodes: random step schedules and user schedules."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["TargetStream", "random_step_values", "sample_schedule", "schedule_from_option"]


def random_step_values(
    rng: np.random.Generator,
    n_values: int,
    lo: float,
    hi: float,
    reversal_probability: float,
    min_gap: float = 0.0,
    start: float | None = None,
) -> list[float]:
    """``n_values`` successive targets of a piecewise-constant schedule in ``[lo, hi]``.

    The first is ``start``, or uniform in ``[lo, hi]``.  At each change the direction flips with
    ``reversal_probability`` and the new value is uniform on that side of 0 (on all of
    ``[lo, hi]`` if that side is empty); with ``min_gap > 0`` it is redrawn (up to 100 times)
    until it differs from the previous value by at least ``min_gap``.  The generator is used
    in exactly this order, so a seed fixes the schedule.
    """
    values = [float(rng.uniform(lo, hi)) if start is None else float(start)]
    while len(values) < n_values:
        prev = values[-1]
        forward = prev >= 0.0
        if rng.uniform() < reversal_probability:
            forward = not forward
        a, b = (max(lo, 0.0), hi) if forward else (lo, min(hi, 0.0))
        if b <= a:
            a, b = lo, hi
        for _ in range(100):
            value = float(rng.uniform(a, b))
            if abs(value - prev) >= min_gap:
                break
        values.append(value)
    return values


def sample_schedule(
    rng: np.random.Generator, target_config: dict[str, Any], target_range: tuple[float, float], steps: int
) -> np.ndarray:
    """Per-step targets of one episode drawn as ``config["target"]`` says.

    ``constant``: one uniform value.  ``steps``: ``n_changes + 1`` holds of at least
    ``min_hold`` steps (the spare steps spread multinomially), values from
    :func:`random_step_values`.  ``schedule`` needs a user schedule and raises.
    """
    lo, hi = target_range
    kind = target_config["kind"]
    if kind == "constant":
        return np.full(steps, rng.uniform(lo, hi))
    if kind == "schedule":
        raise ValueError(
            "config key 'target.kind' = 'schedule' needs reset(options={'target_schedule': ...})"
        )
    min_hold = target_config["min_hold"]
    n_seg = max(1, min(target_config["n_changes"] + 1, steps // min_hold))
    spare = steps - n_seg * min_hold
    lengths = min_hold + rng.multinomial(max(spare, 0), np.full(n_seg, 1.0 / n_seg))
    # one value more than segments: the generator is advanced exactly as by earlier versions
    values = random_step_values(rng, n_seg + 1, lo, hi, target_config["reversal_probability"])
    return np.repeat(values[:n_seg], lengths)[:steps]


def schedule_from_option(schedule: Any, steps: int) -> np.ndarray:
    """A user schedule as per-step targets: a number, per-step values (the last one held), or
    ``[(start_step, value), ...]`` pairs with integer start steps increasing from 0."""
    try:
        arr = np.asarray(schedule, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"reset option 'target_schedule' must be numeric, got {schedule!r}") from None
    if not np.isfinite(arr).all():
        raise ValueError(f"reset option 'target_schedule' must be finite, got {arr.tolist()}")
    if arr.ndim == 0:
        return np.full(steps, float(arr))
    if arr.ndim == 1 and arr.size >= 1:
        out = np.full(steps, arr[-1])
        out[: min(arr.size, steps)] = arr[:steps]
        return out
    if arr.ndim == 2 and arr.shape[1] == 2 and arr.shape[0] >= 1:
        starts = arr[:, 0]
        if starts[0] != 0 or np.any(np.diff(starts) <= 0) or np.any(starts != np.round(starts)):
            raise ValueError(
                "reset option 'target_schedule' pairs (start_step, value) need "
                f"integer, increasing start steps from 0; got {starts.tolist()}"
            )
        idx = np.searchsorted(starts, np.arange(steps), side="right") - 1
        return arr[idx, 1]
    raise ValueError(
        "reset option 'target_schedule' must be a number, a 1-d sequence of "
        f"per-step targets or (start_step, value) pairs; got shape {arr.shape}"
    )


class TargetStream:
    """The random targets of one v1 episode, drawn hold by hold for as long as it lasts.

    ``constant``: one uniform value in ``target_range``.  ``steps``: each hold lasts a uniform
    whole number of steps in ``[min_hold, max_hold]``; the values follow
    :func:`random_step_values` (uniform start, direction flips with ``reversal_probability``).
    The stream has its own generator, so the schedule of a seed is the same however long the
    episode runs and however the steps are fetched (:meth:`take`).
    """

    def __init__(
        self, rng: np.random.Generator, target_config: dict[str, Any], target_range: tuple[float, float]
    ):
        kind = target_config["kind"]
        if kind == "schedule":
            raise ValueError(
                "config key 'target.kind' = 'schedule' needs reset(options={'target_schedule': ...})"
            )
        self.rng = rng
        self.kind = kind
        self.lo, self.hi = float(target_range[0]), float(target_range[1])
        self.min_hold = int(target_config["min_hold"])
        self.max_hold = int(target_config.get("max_hold", target_config["min_hold"]))
        self.reversal_probability = float(target_config["reversal_probability"])
        self._value = float(rng.uniform(self.lo, self.hi))
        self._left = self._hold()

    def _hold(self) -> int:
        if self.kind == "constant":
            return np.iinfo(np.int64).max
        return int(self.rng.integers(self.min_hold, self.max_hold + 1))

    def take(self, n: int) -> np.ndarray:
        """The next ``n`` per-step targets."""
        out = np.empty(n)
        k = 0
        while k < n:
            run = min(self._left, n - k)
            out[k : k + run] = self._value
            k += run
            self._left -= run
            if self._left == 0:
                self._value = random_step_values(
                    self.rng, 2, self.lo, self.hi, self.reversal_probability, start=self._value
                )[1]
                self._left = self._hold()
        return out
