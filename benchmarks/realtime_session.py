"""A whole real-time session, as a lab runs it, and what its recordings lost.

One real (not synthetic) participant runs through a study protocol (default ``thesis-ch8``:
training, 4 open-loop CR drives, 4 closed-loop SPR drives) in real time, against
``cuelab sim emulate`` (a process of its own, as a simulator would be), with:

* a **scripted leader** that reads the console and answers it as a leader would — Enter to
  start each drive, the PR after each drive, each SPR a second after its prompt, "y" for the
  training, breaks skipped (``--keep-breaks`` holds them), "n" to a proposed repeat;
* a **synthetic knob over UDP** (``ratings.inputs.knob.udp.UdpKnobDevice`` in a process of its
  own: handshake, nonce, 100 Hz SAMPLEs of a slow profile), ``session run --knob udp:PORT``;
* **one busy core** beside it (``--busy 1``: a process spinning on one CPU, as the lab PC that
  renders the visuals has).

The study is prepared first (``cuelab study prepare``, timed separately). Printed per trial:
status and attempts, vehicle states sent by the simulator, for every 100 Hz topic the
messages missing from the recording and in how many gaps, deadline misses (closed loop;
every one answered by the MCA's fallback and counted in ``/mca/diagnostics``), step time p50
/ p99, supervision stops, knob samples without a value, datagrams refused; then the targets:
no aborted trial, ≤ 0.1 % missing samples on every 100 Hz topic of every trial, every
deadline miss covered by the fallback and counted. ``--json`` prints the numbers as JSON.

Usage::

    .venv/bin/python benchmarks/realtime_session.py [--protocol thesis-ch8] [--busy 1]
        [--folder DIR] [--keep-breaks] [--json]

Takes about 45 minutes for thesis-ch8 (the drives are real time).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from ratings.recording.reader import read_recording
from study.store.folder import Study

CUELAB = [sys.executable, "-m", "cuelab"]
TOPICS = ("/vehicle/motion", "/sim/command", "/sim/cues", "/sim/actuators",
          "/rating/continuous", "/mca/diagnostics")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _busy() -> None:
    while True:
        pass


def _knob(port: int, raw_max: float, stop) -> None:
    from ratings.inputs.knob.udp import UdpKnobDevice

    def raw(t: float) -> float:  # a participant turning the knob slowly up and down
        return raw_max * (0.45 + 0.3 * math.sin(2 * math.pi * t / 23.0)
                          + 0.1 * math.sin(2 * math.pi * t / 3.1))  # within 0.05-0.85

    device = UdpKnobDevice(port, raw)
    device.run(100.0, until=stop.is_set)


class Leader:
    """Answers the console of a running ``cuelab session run`` as a leader would."""

    def __init__(self, process: subprocess.Popen, keep_breaks: bool, log) -> None:
        self.process, self.keep_breaks, self.log = process, keep_breaks, log
        self.counts: dict[str, int] = {}
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _send(self, text: str, delay: float = 0.0) -> None:
        def send() -> None:
            time.sleep(delay)
            try:
                self.process.stdin.write(text + "\n")
                self.process.stdin.flush()
            except (BrokenPipeError, ValueError):
                pass

        threading.Thread(target=send, daemon=True).start()

    def _count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1

    def _read(self) -> None:
        for line in self.process.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            self.log.write(line + "\n")
            self.log.flush()
            if "Enter: start the drive" in line:
                self._count("drives started")
                self._send("", 0.5)
            elif "post-hoc rating PR" in line:
                self._send("5")
            elif "recorded. Enter to confirm" in line:
                self._send("")
            elif re.search(r"section rating SPR of section \d+ .*type it during the drive", line):
                self._count("SPR entered")
                self._send("4", 1.0)
            elif "section rating SPR of section" in line:
                self._send("4")
            elif "Were the ratings consistent?" in line:
                self._send("y")
            elif line.startswith("break: ") and "skip the rest" in line and not self.keep_breaks:
                self._send("s", 1.0)
            elif "Repeat this trial? [y/n]" in line:
                self._count("repeats proposed")
                self._send("n")
            elif "Enter: repeat now" in line or "abort reason" in line:
                self._count("aborts")
                self._send("" if "Enter:" in line else "t")


def _trial_numbers(study: Study, trial) -> dict:
    recording = read_recording(study.directory / trial.file, warn=False)
    events = recording["/trial/events"]
    link = events.loc[events["kind"] == "bridge_statistics", "detail"]
    link = link.iloc[-1] if len(link) else {}
    sent = link.get("vehicle", {}).get("received", 0) + link.get("vehicle", {}).get("lost", 0)
    row = {"index": trial.index, "code": trial.code, "kind": trial.kind, "loop": trial.loop,
           "attempt": trial.attempt, "status": trial.status, "sent": sent, "topics": {}}
    for topic in TOPICS:
        if topic not in recording.topics or len(recording[topic]) == 0:
            continue
        frame = recording[topic]
        n = len(frame)
        t = np.rint(frame["t [s]"].to_numpy() * 100).astype(np.int64)
        jumps = np.diff(t) - 1
        row["topics"][topic] = {"messages": n, "missing": max(0, sent - n),
                                "gaps": int((jumps > 0).sum()) + int(sent > n and t[-1] < sent - 1)}
    if "/mca/diagnostics" in recording.topics and len(recording["/mca/diagnostics"]):
        d = recording["/mca/diagnostics"]
        missed = (d["missed"].fillna(False).astype(bool) if "missed" in d
                  else np.zeros(len(d), bool))
        step = d["step_ms [ms]"].to_numpy(dtype=float)
        row["deadline_misses"] = int(missed.sum())
        row["fallbacks_counted"] = int((events["kind"] == "deadline_miss").sum())
        row["step_ms_p50"], row["step_ms_p99"] = (float(v) for v in np.percentile(step, [50, 99]))
    row["supervision_stops"] = int((events["kind"] == "supervision_stop").sum())
    if "/rating/continuous" in recording.topics and len(recording["/rating/continuous"]):
        row["knob_invalid"] = int(recording["/rating/continuous"]["value"].isna().sum())
    refused = events.loc[events["kind"].isin(["datagrams_refused", "knob_datagrams_refused"]),
                         "detail"]
    row["refused"] = int(sum(d.get("total", 0) for d in refused))
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protocol", default="thesis-ch8")
    parser.add_argument("--busy", type=int, default=1, help="busy processes beside the session")
    parser.add_argument("--folder", type=Path, default=None)
    parser.add_argument("--keep-breaks", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    folder = args.folder or Path(tempfile.mkdtemp(prefix="cuelab-rt-")) / "study"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    report: dict = {"protocol": args.protocol, "busy": args.busy, "folder": str(folder),
                    "load_average_start": os.getloadavg()}
    subprocess.run([*CUELAB, "study", "init", args.protocol, str(folder)], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    subprocess.run([*CUELAB, "participant", "add", str(folder), "R01"], check=True, env=env,
                   stdout=subprocess.DEVNULL)
    start = time.monotonic()
    subprocess.run([*CUELAB, "study", "prepare", str(folder)], check=True, env=env)
    report["prepare_s"] = time.monotonic() - start
    with Study.open(folder) as study:
        raw_max = study.protocol.knob.raw_max
    sim_port, knob_port = _free_port(), _free_port()
    emulator = subprocess.Popen([*CUELAB, "sim", "emulate", "--port", str(sim_port)], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    busy = [multiprocessing.Process(target=_busy, daemon=True) for _ in range(args.busy)]
    for process in busy:
        process.start()
    stop = multiprocessing.Event()
    knob = multiprocessing.Process(target=_knob, args=(knob_port, raw_max, stop), daemon=True)
    log = open(folder / "session-console.log", "w")  # noqa: SIM115
    try:
        time.sleep(1.0)
        knob.start()
        start = time.monotonic()
        session = subprocess.Popen(
            [*CUELAB, "session", "run", str(folder), "R01", "--sim-port", str(sim_port),
             "--knob", f"udp:{knob_port}", "--leader", "bench"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            env=env, bufsize=1)
        leader = Leader(session, args.keep_breaks, log)
        code = session.wait()
        report["session_s"] = time.monotonic() - start
        report["exit_status"] = code
        report["leader"] = leader.counts
    finally:
        stop.set()
        knob.join(5)
        for process in busy:
            process.terminate()
        emulator.terminate()
        emulator.wait(10)
        log.close()
    report["load_average_end"] = os.getloadavg()
    with Study.open(folder) as study:
        trials = [t for t in study.trials("R01") if t.file]
        report["trials"] = [_trial_numbers(study, t) for t in trials]
        report["aborted"] = sum(t.status == "aborted" for t in study.trials("R01"))
    worst = max((topic["missing"] / max(row["sent"], 1)
                 for row in report["trials"] for topic in row["topics"].values()), default=0.0)
    report["worst_missing_pct"] = 100 * worst
    report["misses_all_counted"] = all(
        row.get("deadline_misses", 0) == row.get("fallbacks_counted", 0)
        for row in report["trials"])
    if args.json:
        print(json.dumps(report, indent=2, default=str))
        return 0
    _print(report)
    return 0


def _print(report: dict) -> None:
    print(f"protocol {report['protocol']}, {report['busy']} busy process(es); study "
          f"{report['folder']}")
    print(f"prepare {report['prepare_s']:.0f} s; session {report['session_s']:.0f} s, exit "
          f"status {report['exit_status']}; leader {report['leader']}")
    print(f"load average at start {report['load_average_start']}, at end "
          f"{report['load_average_end']}")
    print(f"{'trial':>5} {'code':>4} {'loop':>6} {'att':>3} {'status':>9} {'sent':>6}  "
          "missing (gaps) per topic; misses p50/p99 ms; stops; knob invalid; refused")
    for row in report["trials"]:
        topics = " ".join(f"{name.split('/')[-1]} {t['missing']}({t['gaps']})"
                          for name, t in row["topics"].items())
        misses = ""
        if "deadline_misses" in row:
            misses = (f"; misses {row['deadline_misses']} (counted {row['fallbacks_counted']}) "
                      f"{row['step_ms_p50']:.2f}/{row['step_ms_p99']:.2f}")
        print(f"{row['index']:>5} {row['code']:>4} {row['loop']:>6} {row['attempt']:>3} "
              f"{row['status']:>9} {row['sent']:>6}  {topics}{misses}; stops "
              f"{row['supervision_stops']}; knob {row.get('knob_invalid', '-')}; refused "
              f"{row['refused']}")
    print(f"aborted trials: {report['aborted']} (target 0); worst missing share "
          f"{report['worst_missing_pct']:.3f} % (target ≤ 0.1 %); every deadline miss counted "
          f"as a fallback: {report['misses_all_counted']}")


if __name__ == "__main__":
    sys.exit(main())
