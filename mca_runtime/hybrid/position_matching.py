"""Position matching of the hybrid MCA (thesis ch. 8.4.2-8.4.3, eq. 8.4-8.6).

The online driver's position ``A`` is projected orthogonally onto the reference trajectory,
the polyline through the reference positions ``P_k`` (linear interpolation between the
samples). The result is the *interpolation value* ``I_IV``, a fractional sample index of
the reference: ``I_IV = k + u`` for the point ``P_k + u (P_{k+1} - P_k)``.

Eq. 8.4-8.6 compute the projection from the triangle ``A, B, C`` of the online position and
the nearest and second-nearest reference points with Heron's formula: the height
``h_a = 2 A_abc / a`` onto the side ``a = |BC|`` and the foot's distance from ``B``,
``a_l = sqrt(c² - h_a²)``, ``c = |AB|``. Here the same foot is found with the dot product,
``a_l = (A - B)·(C - B) / |C - B|``, which equals eq. 8.6's ``a_l`` (Pythagoras in the right
triangle A, B, foot; tested against Heron's form) but keeps its sign and does not lose
accuracy when ``h_a`` is close to ``c``.

Search (ch. 8.4.3: "in an interval subsequent to the last calculated interpolation value"):
every segment from the current ``I_IV`` forward, up to ``search_length`` metres of reference
path ahead, is a candidate; the one nearest to ``A`` wins. Then:

* **never backwards, no jumps**: ``I_IV`` does not decrease, and advances by at most
  ``max_rate`` reference samples per cycle (a discontinuous index would make the reference
  motion jump — the numerical problems ch. 8.4.3 warns of); so where the reference stood
  still (its positions coincide) and the online driver did not, ``I_IV`` runs through the
  standstill at ``max_rate`` instead of jumping over it;
* **stops**: while the online driver stands (speed below ``standstill_speed``) ``I_IV`` is
  kept — unless the reference stood there as well: then ``I_IV`` runs through the
  reference's standstill in real time (one sample per cycle) and waits at its end, so a
  driver who stops where the reference stopped stays matched one to one;
* **leaving the line**: if the nearest candidate is farther than ``max_offset`` (the driver
  left the road, or the course differs), ``I_IV`` advances by dead reckoning — the online
  speed over the reference speed at ``I_IV`` — until the driver is back near the line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mca_runtime.exceptions import McaConfigError

__all__ = ["Match", "MatchingConfig", "PositionMatcher", "match_drive"]


@dataclass(frozen=True)
class MatchingConfig:
    """Parameters of the position matching.

    Attributes
    ----------
    search_length : float
        Reference path searched ahead of the current match [m].
    max_offset : float
        Largest distance to the reference line that still counts as on it [m].
    max_rate : float
        Largest advance of ``I_IV`` per cycle [reference samples per cycle]; 1 is the
        reference's own pace.
    standstill_speed : float
        Online speed below which the driver counts as standing [m/s].
    """

    search_length: float = 30.0
    max_offset: float = 10.0
    max_rate: float = 4.0
    standstill_speed: float = 0.1

    def __post_init__(self) -> None:
        for name in ("search_length", "max_offset", "max_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise McaConfigError(
                    f"position matching parameter {name!r}: expected a number > 0, got {value}"
                )
        if not (math.isfinite(self.standstill_speed) and self.standstill_speed >= 0):
            raise McaConfigError(
                "position matching parameter 'standstill_speed': expected a number >= 0, "
                f"got {self.standstill_speed}"
            )


@dataclass(frozen=True)
class Match:
    """Result of one matching cycle.

    Attributes
    ----------
    index : float
        ``I_IV``: fractional reference sample index.
    rate : float
        Its advance in this cycle [reference samples per cycle]; a first cycle at rest
        (no predecessor) reports the reference's own pace, 1.
    offset : float
        Distance of the online position from the reference line [m] (from the nearest
        candidate; ``inf`` if none was searched).
    matched : bool
        Whether ``index`` comes from the projection (else: standing or dead reckoning).
    """

    index: float
    rate: float
    offset: float
    matched: bool


class PositionMatcher:
    """Stateful projection of online positions onto a reference trajectory (module docstring).

    Parameters
    ----------
    positions : array_like, shape (N, 2) or (N, 3)
        Reference positions ``I p_V^ref`` in the horizontal plane (a third column is
        ignored) [m].
    speeds : array_like, shape (N,)
        Reference speeds [m/s] (for dead reckoning).
    dt : float
        Cycle time = reference sample time [s].
    config : MatchingConfig, optional
    """

    def __init__(self, positions, speeds, dt: float, config: MatchingConfig | None = None):
        points = np.asarray(positions, dtype=float)[:, :2]
        if points.ndim != 2 or points.shape[0] < 2 or not np.all(np.isfinite(points)):
            raise McaConfigError(
                f"position matching: expected at least 2 finite reference positions, got "
                f"shape {np.shape(positions)}"
            )
        self.config = config or MatchingConfig()
        self.dt = float(dt)
        self._points = points
        self._direction = np.diff(points, axis=0)
        self._length2 = np.einsum("ij,ij->i", self._direction, self._direction)
        self._path = np.concatenate([[0.0], np.cumsum(np.sqrt(self._length2))])
        self._speeds = np.asarray(speeds, dtype=float)
        self._standing = self._speeds <= self.config.standstill_speed
        self._last = points.shape[0] - 1
        self.reset()

    def reset(self) -> None:
        """Back to the start of the reference."""
        self._index = 0.0
        self._first = True  # the first cycle is the reference's first sample

    @property
    def index(self) -> float:
        """The current ``I_IV``."""
        return self._index

    def _project(self, point) -> tuple[float, float]:
        """Nearest candidate ahead: (interpolation value, distance)."""
        start = int(self._index)
        if start >= self._last:
            return float(self._last), float(np.hypot(*(point - self._points[-1])))
        reach = self._path[start] + self.config.search_length
        stop = min(int(np.searchsorted(self._path, reach, side="right")), self._last)
        stop = max(stop, start + 1)
        segments = slice(start, stop)
        base = self._points[segments]
        direction = self._direction[segments]
        length2 = self._length2[segments]
        relative = point - base
        along = np.einsum("ij,ij->i", relative, direction)
        u = np.divide(along, length2, out=np.zeros_like(along), where=length2 > 0)
        u = np.clip(u, 0.0, 1.0)
        u[0] = max(u[0], self._index - start)  # not behind the current match
        foot = base + u[:, None] * direction
        distance = np.hypot(*(point - foot).T)
        best = int(np.argmin(distance))
        return start + best + float(u[best]), float(distance[best])

    def step(self, position, speed: float) -> Match:
        """Match one online sample: position (x, y[, z]) [m] and speed [m/s]."""
        config = self.config
        first, self._first = self._first, False
        if not speed > config.standstill_speed:  # also NaN
            if first:
                return Match(self._index, 1.0, math.nan, False)
            following = min(int(self._index) + 1, self._last)
            if self._standing[following] and self._index < self._last:
                rate = min(1.0, self._last - self._index)  # the reference stood here too
                self._index += rate
                return Match(self._index, rate, math.nan, False)
            return Match(self._index, 0.0, math.nan, False)
        point = np.asarray(position, dtype=float)[:2]
        target, offset = self._project(point)
        matched = offset <= config.max_offset
        if not matched:
            k = min(int(self._index), self._last)
            reference_speed = max(float(self._speeds[k]), config.standstill_speed)
            target = self._index + speed / reference_speed
        new = min(max(target, self._index), self._index + config.max_rate, float(self._last))
        rate = new - self._index
        self._index = new
        return Match(new, rate, offset, matched)


def match_drive(
    reference_positions, reference_speeds, positions, speeds, dt: float,
    config: MatchingConfig | None = None,
) -> np.ndarray:
    """``I_IV`` for every sample of an online drive (batch form of :class:`PositionMatcher`)."""
    matcher = PositionMatcher(reference_positions, reference_speeds, dt, config)
    return np.array([matcher.step(p, v).index
                     for p, v in zip(np.asarray(positions), np.asarray(speeds), strict=True)])
