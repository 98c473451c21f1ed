"""Arrival statistics of a datagram stream: in order, lost, late (out of order), duplicated.

Every stream of the simulator link (:mod:`mca_runtime.link.protocol`) numbers its
datagrams. :class:`SequenceTracker` classifies each arrival by its sequence number — in
order, after a gap (the skipped numbers count as lost), late (arrived after a newer one: no
longer lost, counted late) or duplicate — and keeps the counts and the host receive times,
so that nothing is dropped silently. :class:`LinkStatistics` is a snapshot of one stream,
:class:`BridgeStatistics` that of a whole bridge run (:mod:`mca_runtime.link.bridge`).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field

from mca_runtime.link.protocol import NO_SEQ

__all__ = ["BridgeStatistics", "LinkStatistics", "SequenceTracker"]


@dataclass(frozen=True)
class LinkStatistics:
    """Arrival statistics of one stream (one sender, one message type).

    Attributes
    ----------
    stream : str
        E.g. ``"vehicle"``, ``"status"``, ``"command"``.
    received : int
        Distinct datagrams received (including late ones, excluding duplicates).
    lost : int
        Sequence numbers skipped and not (yet) arrived.
    duplicated : int
        Datagrams whose sequence number had already arrived.
    late : int
        Datagrams that arrived after a newer one (out of order); counted as lost until then.
    max_gap : int
        Most consecutive sequence numbers missing at one jump.
    max_interval_s : float
        Longest host time between two consecutive arrivals [s] (0 with fewer than two).
    last_seq : int
        Newest sequence number received or announced as sent (:meth:`SequenceTracker.
        expect_until`); :data:`NO_SEQ` before the first.
    last_receive_ns, last_receive_wall_ns : int
        Host receive time of the newest arrival: monotonic and wall clock (Unix epoch) [ns];
        0 before the first.
    """

    stream: str
    received: int = 0
    lost: int = 0
    duplicated: int = 0
    late: int = 0
    max_gap: int = 0
    max_interval_s: float = 0.0
    last_seq: int = NO_SEQ
    last_receive_ns: int = 0
    last_receive_wall_ns: int = 0


class SequenceTracker:
    """Classify the sequence numbers of one stream as they arrive (lifecycle: one run).

    Parameters
    ----------
    stream : str
        Name used in statistics and events.
    first : int or None
        The sequence number the stream starts with (0 for streams that restart with every
        START); ``None`` takes the first arrival as the start (lifetime streams).
    window : int
        How many missing sequence numbers are remembered to recognise late arrivals; older
        ones stay counted as lost.
    """

    IN_ORDER = "in_order"
    GAP = "gap"
    LATE = "late"
    DUPLICATE = "duplicate"

    def __init__(self, stream: str, first: int | None = 0, window: int = 4096) -> None:
        self.stream = stream
        self._next = first
        self._window = window
        self._missing: OrderedDict[int, None] = OrderedDict()
        self._counts = {"received": 0, "lost": 0, "duplicated": 0, "late": 0, "max_gap": 0}
        self._max_interval_ns = 0
        self._last_receive = (0, 0)

    def observe(self, seq: int, received_ns: int, received_wall_ns: int) -> tuple[str, int]:
        """Record an arrival; return ``(kind, n_lost)`` with kind one of the class constants.

        ``n_lost`` is the number of sequence numbers skipped by a GAP arrival (else 0).
        """
        previous_ns = self._last_receive[0]
        if previous_ns:
            self._max_interval_ns = max(self._max_interval_ns, received_ns - previous_ns)
        self._last_receive = (received_ns, received_wall_ns)
        counts = self._counts
        if self._next is None:
            self._next = seq
        if seq >= self._next:
            skipped = seq - self._next
            for missing in range(max(self._next, seq - self._window), seq):
                self._missing[missing] = None
            while len(self._missing) > self._window:
                self._missing.popitem(last=False)
            self._next = seq + 1
            counts["received"] += 1
            counts["lost"] += skipped
            counts["max_gap"] = max(counts["max_gap"], skipped)
            return (self.GAP, skipped) if skipped else (self.IN_ORDER, 0)
        if seq in self._missing:
            del self._missing[seq]
            counts["received"] += 1
            counts["lost"] -= 1
            counts["late"] += 1
            return self.LATE, 0
        counts["duplicated"] += 1
        return self.DUPLICATE, 0

    def observe_range(self, first: int, count: int, received_ns: int,
                      received_wall_ns: int) -> tuple[str, int]:
        """Record the arrival of a block carrying ``first`` … ``first + count − 1``.

        Returns ``(kind, n_lost)`` as :meth:`observe`: IN_ORDER or GAP when the block starts
        at or after the next expected number (every number in it counts as received). A block
        starting before it is counted number by number and is DUPLICATE if it repeats any
        number already received, else LATE (it brings numbers counted lost).
        """
        if self._next is None or first >= self._next:
            kind, lost = self.observe(first, received_ns, received_wall_ns)
            self._next = first + count
            self._counts["received"] += count - 1
            return kind, lost
        kinds = {self.observe(seq, received_ns, received_wall_ns)[0]
                 for seq in range(first, first + count)}
        return (self.DUPLICATE if self.DUPLICATE in kinds else self.LATE), 0

    def expect_until(self, last_seq: int) -> int:
        """Account for trailing loss: the sender says ``last_seq`` was its last; return lost."""
        if last_seq == NO_SEQ or (self._next is not None and last_seq < self._next):
            return 0
        start = 0 if self._next is None else self._next
        skipped = last_seq + 1 - start
        for missing in range(max(start, last_seq + 1 - self._window), last_seq + 1):
            self._missing[missing] = None
        self._next = last_seq + 1
        self._counts["lost"] += skipped
        self._counts["max_gap"] = max(self._counts["max_gap"], skipped)
        return skipped

    def statistics(self) -> LinkStatistics:
        """Snapshot of the counts so far."""
        return LinkStatistics(
            stream=self.stream,
            max_interval_s=self._max_interval_ns * 1e-9,
            last_seq=NO_SEQ if self._next is None or self._next == 0 else self._next - 1,
            last_receive_ns=self._last_receive[0],
            last_receive_wall_ns=self._last_receive[1],
            **self._counts,
        )


@dataclass(frozen=True)
class BridgeStatistics:
    """Link statistics of the current (or last) run.

    Attributes
    ----------
    vehicle, status, fault : LinkStatistics
        Arrivals of the three incoming streams.
    commands_sent : int
    commands_acknowledged : int
        Commands the simulator acknowledged with a STATUS.
    commands_refused : int
        Acknowledged commands the simulator did not execute (beyond a limit, HOLD, ESTOP).
    superseded : int
        Vehicle states received in order but never delivered, because
        :meth:`~mca_runtime.link.bridge.Bridge.latest_vehicle_sample` returned a newer one.
    stale : int
        Vehicle states that arrived outside a run (before START was acknowledged).
    bad_datagrams : dict of str to int
        Datagrams that could not be used, by reason (``magic``, ``version``, ``length``, ...,
        ``foreign`` sender address, ``other_sender`` = a second vehicle stream, ``direction`` =
        a message type the bridge never receives).
    faults : int
        FAULT messages received.
    round_trip_ms : dict of str to float
        Command → STATUS round trip: ``p50``, ``p99``, ``max`` [ms] (empty before the first).
    """

    vehicle: LinkStatistics
    status: LinkStatistics
    fault: LinkStatistics
    commands_sent: int
    commands_acknowledged: int
    commands_refused: int
    superseded: int
    stale: int
    bad_datagrams: Mapping[str, int]
    faults: int
    round_trip_ms: Mapping[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        """JSON-serialisable form (for summaries and ``/trial/events``)."""
        out: dict[str, object] = {}
        for key, value in self.__dict__.items():
            out[key] = dict(value.__dict__) if isinstance(value, LinkStatistics) else value
        out["bad_datagrams"] = dict(self.bad_datagrams)
        out["round_trip_ms"] = dict(self.round_trip_ms)
        return out
