"""Latency and throughput of the simulator link over loopback UDP, against bare UDP.

Two measurements, each side by side with a baseline that does the same datagram exchange
with bare Python sockets and no protocol (the floor any Python implementation pays):

* **real time** — the emulator (``cuelab sim emulate``, a separate process) sends vehicle
  states at 100 Hz; the bridge answers each with a command at once. Reported: the command →
  STATUS round trip (p50/p99/max) and the one-way vehicle-state latency (kernel receive
  stamp − sender's ``sent_ns``), lost datagrams. Baseline: a 228-byte datagram every 10 ms
  to an echo process that answers with 112 + 116 bytes.
* **lockstep** — a whole drive through bridge + emulator with a constant command (no MCA
  cost), as samples per second: emulator in a separate process (how ``cuelab sim emulate``
  runs), and in-process in a thread (the test/demo API, sharing the GIL). Baseline: the
  same ping-pong with bare sockets.

Run: ``.venv/bin/python benchmarks/bridge_latency.py [--duration 30] [--drive training]
[--json]``.
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import subprocess
import sys
import time

import numpy as np
from tqdm import tqdm

from mca_runtime.emulator.config import EmulatorConfig
from mca_runtime.emulator.server import Emulator
from mca_runtime.link.bridge import Bridge
from mca_runtime.link.config import BridgeConfig
from mca_runtime.manoeuvres.catalogue import load_manoeuvre
from mca_runtime.motion import SAMPLE_TIME, SimCommand
from mca_runtime.simulator.definition import load_simulator

_CLI = "import sys, cuelab.cli; sys.exit(cuelab.cli.main())"
_ECHO = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
status, vehicle = bytes(132), bytes(136)   # header + payload of STATUS and VEHICLE_STATE
while True:
    data, peer = s.recvfrom(512)
    if data == b"quit":
        break
    s.sendto(status, peer); s.sendto(vehicle, peer)
"""
_COMMAND_BYTES = 248  # header + COMMAND payload


def _spawn(args: list[str], pattern: str) -> tuple[subprocess.Popen, int]:
    process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = process.stdout.readline()
    match = re.search(pattern, line)
    if match is None:
        process.kill()
        raise SystemExit(f"bridge_latency: could not start {args[2:]}: {line!r}")
    return process, int(match.group(1))


def _emulator_process(drive: str, lockstep: bool) -> tuple[subprocess.Popen, int]:
    mode = ["--lockstep"] if lockstep else []
    args = [sys.executable, "-c", _CLI, "sim", "emulate", "--port", "0", "--manoeuvre", drive]
    return _spawn(args + mode, r"127\.0\.0\.1:(\d+)")


def _stop(process: subprocess.Popen) -> None:
    process.terminate()
    process.wait(timeout=10)


def _quantiles_ms(values_ns: np.ndarray) -> dict[str, float]:
    ms = np.asarray(values_ns, dtype=float) * 1e-6
    p50, p99 = np.percentile(ms, [50, 99])
    return {"p50": round(p50, 4), "p99": round(p99, 4), "max": round(ms.max(), 4), "n": ms.size}


def _command(t: float) -> SimCommand:
    zero = np.zeros(9)
    return SimCommand(t, zero, zero, zero)


def real_time(drive: str, duration_s: float) -> dict:
    """Round trip and one-way latency at 100 Hz with the emulator in its own process."""
    process, port = _emulator_process(drive, lockstep=False)
    one_way = []
    try:
        with Bridge(BridgeConfig(simulator_port=port)) as bridge:
            bridge.start()
            for _ in tqdm(range(int(duration_s / SAMPLE_TIME)), desc="real time", unit="cycle"):
                received = bridge.receive_vehicle()
                bridge.send_command(_command(received.sample.t))
                one_way.append(received.received_ns - received.sent_ns)
            stats = bridge.stop()
            round_trips = bridge.round_trip_times_ns()
    finally:
        _stop(process)
    return {
        "round_trip_ms": _quantiles_ms(round_trips),
        "vehicle_one_way_ms": _quantiles_ms(np.array(one_way)),
        "vehicle_lost": stats.vehicle.lost,
        "vehicle_late": stats.vehicle.late,
        "commands_sent": stats.commands_sent,
        "commands_acknowledged": stats.commands_acknowledged,
    }


def _echo_round_trips(duration_s: float) -> np.ndarray:
    process, port = _spawn([sys.executable, "-c", _ECHO], r"^(\d+)")
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    payload = bytes(_COMMAND_BYTES)
    times = []
    try:
        next_ns = time.monotonic_ns()
        for _ in tqdm(range(int(duration_s / SAMPLE_TIME)), desc="bare UDP", unit="cycle"):
            next_ns += int(SAMPLE_TIME * 1e9)
            sent = time.monotonic_ns()
            client.sendto(payload, ("127.0.0.1", port))
            client.recvfrom(512)
            times.append(time.monotonic_ns() - sent)
            client.recvfrom(512)
            time.sleep(max(0.0, (next_ns - time.monotonic_ns()) * 1e-9))
        client.sendto(b"quit", ("127.0.0.1", port))
        process.wait(timeout=10)
    finally:
        client.close()
        process.kill()
    return np.array(times)


def _lockstep_bridge(port: int) -> tuple[int, float]:
    with Bridge(BridgeConfig(simulator_port=port, lockstep=True)) as bridge:
        bridge.start()
        start = time.perf_counter()
        n = 0
        for received in bridge.vehicle_samples():
            bridge.send_command(_command(received.sample.t))
            n += 1
        elapsed = time.perf_counter() - start
        stats = bridge.stop()
    if stats.vehicle.lost or stats.commands_acknowledged != n:
        raise SystemExit(f"bridge_latency: lockstep run lost data: {stats.as_dict()}")
    return n, elapsed


def lockstep(drive: str) -> dict:
    """Samples per second in lockstep: separate process, in-process thread, bare UDP."""
    process, port = _emulator_process(drive, lockstep=True)
    try:
        n, process_s = _lockstep_bridge(port)
    finally:
        _stop(process)
    emulator = Emulator(
        EmulatorConfig(lockstep=True), load_simulator("dim"), load_manoeuvre(drive)
    ).start_background()
    try:
        _, thread_s = _lockstep_bridge(emulator.port)
    finally:
        emulator.stop()
    echo, echo_port = _spawn([sys.executable, "-c", _ECHO], r"^(\d+)")
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    payload = bytes(_COMMAND_BYTES)
    start = time.perf_counter()
    for _ in range(n):
        client.sendto(payload, ("127.0.0.1", echo_port))
        client.recvfrom(512)
        client.recvfrom(512)
    echo_s = time.perf_counter() - start
    client.sendto(b"quit", ("127.0.0.1", echo_port))
    echo.wait(timeout=10)
    client.close()
    return {
        "samples": n,
        "drive_s": round(n * SAMPLE_TIME, 1),
        "process_samples_per_s": round(n / process_s),
        "thread_samples_per_s": round(n / thread_s),
        "bare_udp_exchanges_per_s": round(n / echo_s),
        "process_speed_up_vs_real_time": round(n * SAMPLE_TIME / process_s, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=30.0, help="real-time part [s]")
    parser.add_argument("--drive", default="training", help="manoeuvre played (default training)")
    parser.add_argument("--json", action="store_true", help="print JSON only")
    args = parser.parse_args()
    if load_manoeuvre(args.drive).duration < args.duration:
        raise SystemExit(f"bridge_latency: {args.drive} is shorter than {args.duration} s")
    result = {
        "real_time": real_time(args.drive, args.duration),
        "real_time_baseline_bare_udp": {
            "round_trip_ms": _quantiles_ms(_echo_round_trips(args.duration))
        },
        "lockstep": lockstep(args.drive),
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    rt, base, ls = result["real_time"], result["real_time_baseline_bare_udp"], result["lockstep"]
    print(f"real time, {args.duration:g} s at 100 Hz, emulator in its own process:")
    for name, q in (("command → STATUS round trip", rt["round_trip_ms"]),
                    ("  baseline bare UDP echo", base["round_trip_ms"]),
                    ("vehicle state one way", rt["vehicle_one_way_ms"])):  # fmt: skip
        print(f"  {name:30s} p50 {q['p50']:.3f} ms  p99 {q['p99']:.3f} ms  max {q['max']:.3f} ms")
    print(f"  vehicle states lost {rt['vehicle_lost']}, late {rt['vehicle_late']}; commands "
          f"sent {rt['commands_sent']}, acknowledged {rt['commands_acknowledged']}")  # fmt: skip
    print(f"lockstep, {args.drive} ({ls['samples']} samples, {ls['drive_s']} s of driving):")
    print(f"  emulator process  {ls['process_samples_per_s']:7d} samples/s "
          f"({ls['process_speed_up_vs_real_time']}× real time)")  # fmt: skip
    print(f"  emulator thread   {ls['thread_samples_per_s']:7d} samples/s")
    print(f"  baseline bare UDP {ls['bare_udp_exchanges_per_s']:7d} exchanges/s")


if __name__ == "__main__":
    main()
