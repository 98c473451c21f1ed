"""The live state of one drive of a session and how each sample of it is recorded.

A :class:`Drive` belongs to one :func:`study.session.trial.run_trial`: it writes what the
simulator sent and what was sent back into the trial's :class:`ratings.recording.recorder.Recorder`
— one sample at a time (:meth:`Drive.sample`; a real-time drive's :class:`LiveSample` through
:meth:`Drive.live`) or, in a fast open-loop session, a lockstep block at a time
(:meth:`Drive.sample_block`, the same messages, events and console interaction) — and keeps
the section the car is in, the events still to write, the ratings entered so far, the
leader's abort request and the counts of the drive's :class:`~study.session.quality.DriveQuality`.
A knob that stops giving valid values is flagged in the recording (``knob_invalid`` /
``knob_valid`` events), never left as a silent stretch of nulls. :class:`DriveAbortError`
ends a drive early.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mca_runtime.link.config import ReceivedBlock, ReceivedVehicle
from mca_runtime.link.protocol import SimulatorState
from mca_runtime.mca import McaEvent
from mca_runtime.simulator.actuators import actuator_sample
from mca_runtime.simulator.kinematics import cues_sample
from mca_runtime.simulator.workspace import check_sample
from ratings.inputs.knob.sampler import Knob
from ratings.inputs.leader_ratings import PosthocRating, SectionRating
from ratings.recording.messages import (
    actuators_columns,
    command_columns,
    cues_columns,
    event_message,
    vehicle_columns,
)
from ratings.recording.recorder import Recorder
from ratings.recording.run_recording import write_sample
from ratings.recording.topics import (
    ACTUATORS,
    COMMAND,
    CONTINUOUS,
    CUES,
    EVENTS,
    POSTHOC,
    SECTION,
    VEHICLE,
)
from study.session.context import TrialContext
from study.session.drive_process import LiveSample
from study.session.motions import PreparedMotion
from study.session.quality import DriveQuality
from study.store.states import AbortReason
from study.synthetic.participant import omi_channels

__all__ = ["Drive", "DriveAbortError", "ForwardedKnob"]

_STOPPED = (SimulatorState.HOLD, SimulatorState.ESTOP)


class DriveAbortError(Exception):
    """Ends a drive early (internal)."""

    def __init__(self, reason: str | None, detail: str, lost: bool = False) -> None:
        super().__init__(detail)
        self.reason, self.detail, self.lost = reason, detail, lost


class ForwardedKnob:
    """A knob value that arrives with each sample (forwarded, or read by the drive process)."""

    def __init__(self) -> None:
        self.raw: float | None = None

    def read(self, t: float) -> float | None:
        return self.raw


class Drive:
    """The live state of one drive: recorder, sections, ratings, abort request, quality."""

    def __init__(self, ctx: TrialContext, recorder: Recorder) -> None:
        self.ctx, self.rec = ctx, recorder
        trial = ctx.trial
        self.code = trial.code
        self.wants_cr = "CR" in trial.ratings
        self.rated = set(trial.sections) if "SPR" in trial.ratings else set()
        self.names = ctx.vehicle.section_names
        self.section = 0
        self.station = 0.0
        self.forwarded = ForwardedKnob() if ctx.knob_source is None else None
        source = ctx.knob_source if ctx.knob_source is not None else self.forwarded
        self.knob = Knob(source, recorder.knob_calibration) if self.wants_cr else None
        self.knob_value: float | None = None
        self._knob_flag = "ok"
        self.spr: dict[int, tuple[int, int, float]] = {}  # section → (store id, record, value)
        self.pr: tuple[int, int] | None = None
        self.abort_requested = False
        self.events: list[tuple[float, str, dict]] = []
        self.t = 0.0
        self.samples = 0
        self.upcoming = 0  # open loop: index of the motion's next event to copy
        self.bar = None if ctx.progress is None else ctx.progress(ctx.vehicle.n, trial.code)
        # quality counts
        self._last_seq = -1
        self.missing = self.gaps = 0
        self.deadline_misses = self.supervision_stops = 0
        self.knob_samples = self.knob_invalid = self.knob_gaps = 0
        self.refused = 0

    # -- events ------------------------------------------------------------------------------

    def event(self, t: float, kind: str, **detail: Any) -> None:
        self.events.append((t, kind, detail))

    def mca_events(self, events: list[McaEvent] | tuple[McaEvent, ...]) -> None:
        for e in events:
            self.events.append((e.t, e.kind, dict(e.detail)))
            self.supervision_stops += e.kind == "supervision_stop"

    def link_events(self, events: list[McaEvent]) -> None:
        # A link event is never later than the last sample recorded: states received after
        # an abort (or the rest of its block) are not part of the drive.
        for e in events:
            self.events.append((min(e.t, self.t), e.kind, dict(e.detail)))
            if e.kind == "datagrams_refused":
                self.refused += int(e.detail.get("total", 0))

    def flush_events(self) -> None:
        if self.ctx.bridge is not None:
            self.link_events(self.ctx.bridge.drain_events())
        take_events = getattr(self.ctx.knob_events, "take_events", None)
        if take_events is not None:  # what happened to the knob's input (gaps, refusals ...)
            for t, kind, detail in take_events():
                self.events.append((self.t if t is None else t, kind, detail))
                self.knob_gaps += kind == "knob_datagram_gap"
                if kind == "knob_datagrams_refused":
                    self.refused += int(detail.get("total", 0))
        self.events.sort(key=lambda e: e[0])
        for t, kind, detail in self.events:
            self.rec.write(EVENTS, event_message(max(t, 0.0), kind, detail))
        self.events.clear()

    # -- one sample ----------------------------------------------------------------------------

    def live(self, s: LiveSample) -> None:
        """Record one state of a real-time drive (answered in the drive process)."""
        received = ReceivedVehicle(s.sample, s.seq, s.sent_ns, s.received_ns,
                                   s.received_wall_ns, s.knob_raw)
        command, prepared = s.command, self.ctx.prepared
        if prepared is not None:
            k = s.seq
            f, omega = prepared.cue_f[k], prepared.cue_omega[k]
            states, in_limits = prepared.actuators.sample(k), bool(prepared.in_limits[k])
        else:
            definition = self.ctx.definition
            pos, vel, acc = command.pos, command.vel, command.acc
            f, omega = cues_sample(definition, pos, vel, acc)
            states = actuator_sample(definition, pos, vel, acc)
            in_limits = check_sample(definition, pos, vel, acc, states).in_limits
        self.mca_events(s.events)
        self.sample(received, command, f, omega, states, in_limits, s.diagnostics)

    def sample(self, received: ReceivedVehicle, command: Any, f: Any, omega: Any,
               actuators: Any, in_limits: bool, diagnostics: dict[str, Any] | None) -> None:
        s = received.sample
        t = s.t
        if self.samples == 0:
            self.event(t, "trial_start")
        self._count_seq(received.seq, 1)
        self.t = t
        write_sample(self.rec, s, command, f, omega, actuators, in_limits, diagnostics)
        if diagnostics is not None and diagnostics.get("missed"):
            self.deadline_misses += 1
        if self.knob is not None:
            if self.forwarded is not None:
                raw = received.knob_raw
                self.forwarded.raw = None if math.isnan(raw) else raw
            knob = self.knob.sample(t)
            self.knob_value = knob.value
            self._knob_quality(t, knob.flag)
            self.rec.write(CONTINUOUS, knob.message())
        if self.ctx.rater is not None and self.ctx.prepared is None:
            self.ctx.rater.observe(omi_channels(s.f, s.omega, f, omega), s.section)
        self._sections(s.section, t, s.s)
        self.station = s.s
        self.samples += 1
        if self.bar is not None:
            self.bar.update(1)
        self.flush_events()
        self._interact(t)
        if self.ctx.fast:
            self._check_following()

    def _count_seq(self, seq: int, n: int) -> None:
        if seq > self._last_seq + 1:
            self.missing += seq - self._last_seq - 1
            self.gaps += 1
        self._last_seq = max(self._last_seq, seq + n - 1)

    def _knob_quality(self, t: float, flag: str) -> None:
        self.knob_samples += 1
        self.knob_invalid += flag != "ok"
        if flag != self._knob_flag:
            self._knob_flag_change(t, flag)

    def _knob_flag_change(self, t: float, flag: str) -> None:
        """Flag in the recording where the knob stops (or starts again) giving valid values."""
        if flag == "ok":
            self.event(t, "knob_valid", was=self._knob_flag)
        else:
            self.event(t, "knob_invalid", flag=flag)
        self._knob_flag = flag

    def _sections(self, section: int, t: float, station: float) -> None:
        if section == self.section:
            return
        previous, self.section = self.section, section
        if previous:
            self.exit_section(previous, t, station)
        if section:
            self.event(t, "section_enter", section=section, name=self.section_name(section),
                       s=station)

    def exit_section(self, section: int, t: float, station: float, *,
                     final: bool = False) -> None:
        self.event(t, "section_exit", section=section, name=self.section_name(section), s=station)
        if section not in self.rated:
            return
        self.event(t, "spr_prompt", section=section)
        self.flush_events()
        if self.ctx.fast or final:
            self.ctx.console.ask_section(self.code, section, self.section_name(section),
                                         lambda value: self.record_section(section, value))
        else:
            self.ctx.console.announce_section(self.code, section, self.section_name(section))

    def section_name(self, section: int) -> str:
        """Return the name of a section id (empty outside the course's sections)."""
        return self.names[section - 1] if 0 < section <= len(self.names) else ""

    def interact(self, t: float) -> None:
        """Show the status line and act on what the leader typed (also between samples)."""
        self._interact(t)

    def _interact(self, t: float) -> None:
        console = self.ctx.console
        if not self.ctx.fast:
            console.live(t, self.ctx.vehicle.duration, self.knob_value, knob=self.wants_cr)
        action = console.poll(t)
        if action is not None:
            self._act(action)

    def _act(self, action: tuple[str, Any]) -> None:
        kind, value = action
        if kind == "abort":
            self.abort_requested = True
        elif kind in ("section", "correct"):
            section, rating = value
            if kind == "correct" and section not in self.spr:
                self.ctx.console.say(f"  no SPR of section {section} to correct yet")
                return
            old = self.record_section(section, rating)
            if kind == "correct":
                self.ctx.console.say(f"  SPR {section}: {old:g} → {rating:g} (corrected)")

    def _check_following(self) -> None:
        state = self.ctx.bridge.simulator_state
        if state in _STOPPED:
            faults = self.ctx.bridge.faults
            why = faults[-1].text if faults else "no fault reported"
            raise DriveAbortError(AbortReason.TECHNICAL,
                                  f"simulator stopped following ({state.name}): {why}")

    def quality(self, sent_last_seq: int | None = None) -> DriveQuality:
        """Return the drive's quality (``sent_last_seq``: the last state the simulator sent)."""
        missing, gaps = self.missing, self.gaps
        if sent_last_seq is not None and sent_last_seq > self._last_seq:
            missing += sent_last_seq - self._last_seq
            gaps += 1
        return DriveQuality(self.samples, missing, gaps, self.ctx.prepared is None,
                            self.deadline_misses, self.supervision_stops, self.knob_samples,
                            self.knob_invalid, self.knob_gaps, self.refused)

    # -- a block of samples (fast open loop) ---------------------------------------------------

    def keys(self, t: np.ndarray) -> tuple[int, dict[int, tuple[str, Any]]]:
        """Poll the console at each sample time of a block, as the per-sample loop does.

        Returns how many samples the drive takes from the block (up to and including one
        where abort is typed) and the other actions by sample index.
        """
        actions = {}
        for i, ti in enumerate(t.tolist()):
            action = self.ctx.console.poll(ti)
            if action is None:
                continue
            actions[i] = action
            if action[0] == "abort":
                return i + 1, actions
        return t.shape[0], actions

    def sample_block(self, block: ReceivedBlock, n: int, prepared: PreparedMotion,
                     actions: dict[int, tuple[str, Any]]) -> None:
        """Record the first ``n`` samples of a block answered with the motion's commands.

        The same messages, events and console interaction as :meth:`sample` for each: the
        block is written in segments that end at a section change, a typed key or the last
        sample of a second, and after each segment its events are written and the section
        change or key is handled, as after that sample.
        """
        records, k0 = block.records[:n], block.seq
        self._count_seq(k0, n)
        t, section = records["t"], records["section"]
        before = np.concatenate(([self.section], section[:-1]))
        second = np.floor(t)
        ends = set(np.flatnonzero(section != before).tolist()) | set(actions) | {n - 1}
        ends |= set((np.flatnonzero(second[1:] != second[:-1])).tolist())
        start, upcoming = 0, self.upcoming
        events = prepared.events
        for end in sorted(ends):
            while upcoming < len(events) and events[upcoming].t <= t[end]:
                self.mca_events([events[upcoming]])
                upcoming += 1
            if self.samples == 0:
                self.event(float(t[0]), "trial_start")
            self._write_segment(records[start:end + 1], k0 + start, prepared)
            self.t, self.station = float(t[end]), float(records["s"][end])
            self._sections(int(section[end]), self.t, self.station)
            self.samples += end + 1 - start
            if self.bar is not None:
                self.bar.update(end + 1 - start)
            self.flush_events()
            if end in actions:
                self._act(actions[end])
            start = end + 1
        self.upcoming = upcoming
        self._check_following()

    def _write_segment(self, records: np.ndarray, k: int, prepared: PreparedMotion) -> None:
        sim, a = prepared.sim, prepared.actuators
        t, stop = records["t"], k + records.shape[0]
        blocks = {
            VEHICLE: vehicle_columns(t, records["f"], records["omega"], records["p"],
                                     records["heading"], records["speed"], records["s"],
                                     records["section"]),
            COMMAND: command_columns(sim.t[k:stop], sim.pos[k:stop], sim.vel[k:stop],
                                     sim.acc[k:stop]),
            CUES: cues_columns(t, prepared.cue_f[k:stop], prepared.cue_omega[k:stop]),
            ACTUATORS: actuators_columns(
                t, a.tripod_length[k:stop], a.tripod_vel[k:stop], a.tripod_acc[k:stop],
                a.hexapod_length[k:stop], a.hexapod_vel[k:stop], a.hexapod_acc[k:stop],
                prepared.in_limits[k:stop]),
        }
        if self.knob is not None:
            knob = blocks[CONTINUOUS] = self.knob.sample_block(t)
            values, raw = knob["value"], knob["raw"]
            flags = np.where(~np.isnan(values), "ok",
                             np.where(np.isfinite(raw), "out_of_range", "not_finite"))
            self.knob_samples += values.size
            self.knob_invalid += int((flags != "ok").sum())
            previous = np.concatenate(([self._knob_flag], flags[:-1]))
            for i in np.flatnonzero(flags != previous).tolist():  # as sample by sample
                self._knob_flag_change(float(t[i]), str(flags[i]))
            last = values[-1]
            self.knob_value = None if math.isnan(last) else float(last)
        cached = {name: (encoded, k) for name, encoded in prepared.telemetry.items()}
        self.rec.write_block(blocks, cached)

    # -- ratings -------------------------------------------------------------------------------

    def record_section(self, section: int, value: float) -> float | None:
        """Record an SPR (a correction if the section has one); return the value it replaces."""
        previous = self.spr.get(section)
        entry = SectionRating(self.rec.last_t, section, value, self.ctx.entered_by,
                              replaces=None if previous is None else previous[1])
        record = self.rec.write(SECTION, entry.message())
        stored = self.ctx.study.record_section_rating(
            self.ctx.trial.participant, section, value, entered_by=self.ctx.entered_by,
            replaces=None if previous is None else previous[0])
        self.spr[section] = (stored.id, record, value)
        return None if previous is None else previous[2]

    def record_posthoc(self, value: float) -> None:
        entry = PosthocRating(self.rec.last_t, value, self.ctx.entered_by)
        record = self.rec.write(POSTHOC, entry.message())
        stored = self.ctx.study.record_posthoc(
            self.ctx.trial.participant, value, entered_by=self.ctx.entered_by,
            replaces=None if self.pr is None else self.pr[0])
        self.pr = (stored.id, record)

    def close_bar(self) -> None:
        if self.bar is not None:
            self.bar.close()
