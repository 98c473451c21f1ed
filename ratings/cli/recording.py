"""``cuelab recording check``: integrity, rates, gaps, schema validity, recovered/lost data.

Both format versions (docs/recording.md). Exit status: 0 the recording is clean; 1 it is
damaged or incomplete but was read (what was recoverable is reported); 2 it is unreadable
(not MCAP, nothing recoverable) or the command line is wrong. A reader that closes the pipe
early (``recording check FILE | head``) ends the output, not the command: no traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from mca_runtime.cli.registry import CommandRegistry

EXIT_CLEAN, EXIT_DAMAGED = 0, 1


def register(commands: CommandRegistry) -> None:
    """Add ``recording check`` to the ``recording`` group."""
    parser = commands.group("recording").add_parser(
        "check",
        help="check a trial recording: integrity, rates, gaps, schema validity, lost data",
        description=(
            "Read a trial recording (MCAP, format 1 or 2) as the analysis does, validate "
            "every message (JSON messages with their stored JSON Schema, CDR messages with "
            "their ros2msg layout: size, header, finite numbers, bounds, missing-value "
            "flags), verify the file's structure (chunk CRCs, message indexes, the summary "
            "section's CRC, chunk/attachment/metadata indexes and statistics against the "
            "data), and report the trial metadata and the resolved configuration of the MCA "
            "that made the motion (preset, every weight, horizons, solver and settings, sha256 "
            "of each parameter file), topics, message counts, duration, rates, gaps, invalid "
            "messages, and what was recovered or lost from an unfinished or damaged file. "
            "Exit status: 0 clean, 1 damaged but recovered, 2 unreadable."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("file", type=Path, metavar="FILE.mcap", help="the recording")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--unblinded", action="store_true",
                        help="show a study trial's condition, MCA and MCA configuration (hidden "
                             "by default: they would unblind the leader)")
    parser.set_defaults(func=_check)


def report(recording: Any, *, unblinded: bool = False) -> dict[str, Any]:
    """Build the check report of a read :class:`ratings.recording.reader.Recording` (JSON-ready).

    A study trial's condition, MCA and configuration are left out unless ``unblinded``
    (:meth:`ratings.recording.metadata.TrialMetadata.blinded`).
    """
    topics = {}
    for name, frame in recording.topics.items():
        stats = recording.stats[name]
        t = frame["t [s]"].to_numpy() if len(frame) else None
        span = float(t[-1] - t[0]) if t is not None and len(t) > 1 else 0.0
        rate = recording.channel_metadata.get(name, {}).get("rate_hz")
        topics[name] = {
            "messages": stats.messages,
            "invalid": stats.invalid,
            "first_t_s": float(t[0]) if t is not None else None,
            "last_t_s": float(t[-1]) if t is not None else None,
            "rate_hz": (len(t) - 1) / span if span > 0 and rate else None,
            "nominal_rate_hz": float(rate) if rate else None,
            "gaps": stats.gaps,
            "missing_samples": stats.missing,
        }
    shown = recording.metadata
    if shown is not None and not unblinded:
        shown = shown.blinded()
    metadata = shown.to_record() if shown else None
    mca_config = shown.mca_config if shown else None
    loss = recording.loss
    return {
        "file": str(recording.path),
        "size_bytes": recording.path.stat().st_size,
        "clean": recording.clean,
        "finished": recording.finished,
        "duration_s": recording.duration,
        "chunks": recording.chunks,
        "format_version": recording.format_version,
        "metadata": metadata,
        "mca_config": mca_config,
        "attachments": [
            {"name": a.name, "media_type": a.media_type, "bytes": len(a.data), "sha256": a.sha256}
            for a in recording.attachments
        ],
        "topics": topics,
        "other_topics": dict(recording.other_topics),
        "lost": None
        if loss is None
        else {
            "stopped_at_s": loss.stopped_at,
            "unreadable_bytes": loss.unreadable_bytes,
            "unreadable_seconds": loss.unreadable_seconds,
            "summary": loss.describe(),
        },
        "problems": [
            {"kind": p.kind, "topic": p.topic, "record": p.index, "message": p.message}
            for p in recording.problems
        ],
    }


def _text(data: dict[str, Any]) -> str:
    state = "clean" if data["clean"] else "DAMAGED"
    lines = [
        f"{data['file']}: {state}, {'finished' if data['finished'] else 'NOT finished'}, "
        f"{data['duration_s']:.2f} s, {data['size_bytes'] / 1e6:.2f} MB, {data['chunks']} chunks, "
        f"format {data['format_version'] or 'unknown'}"
    ]
    if data["metadata"]:
        m = data["metadata"]
        lines.append(
            f"trial: study {m['study'] or '-'}, participant {m['participant'] or '-'}, "
            f"trial {m['trial_index'] or '-'}, condition {m['condition'] or '-'} "
            f"(code {m['blinded_code'] or '-'}), repetition {m['repetition'] or '-'}"
            + (", SYNTHETIC" if m["synthetic"] == "true" else "")
        )
    if data["mca_config"]:
        lines.append("MCA configuration: " + json.dumps(data["mca_config"], indent=2,
                                                       sort_keys=True).replace("\n", "\n  "))
    elif data["metadata"] and data["metadata"]["condition"] == "(blinded)":
        lines.append("MCA configuration: hidden in a study trial (--unblinded shows it)")
    elif data["metadata"]:
        lines.append("MCA configuration: not recorded (a recording made before issue 17, or "
                     "an external motion)")
    for attachment in data["attachments"]:
        lines.append(
            f"attachment: {attachment['name']} ({attachment['bytes']} bytes, "
            f"sha256 {attachment['sha256'][:12]}...)"
        )
    lines.append(
        f"{'topic':22} {'messages':>9} {'invalid':>8} {'rate Hz':>8} {'gaps':>6} "
        f"{'missing':>8} {'first s':>9} {'last s':>9}"
    )
    for name, t in data["topics"].items():
        rate = f"{t['rate_hz']:.2f}" if t["rate_hz"] else "-"
        first = f"{t['first_t_s']:.2f}" if t["first_t_s"] is not None else "-"
        last = f"{t['last_t_s']:.2f}" if t["last_t_s"] is not None else "-"
        lines.append(
            f"{name:22} {t['messages']:9d} {t['invalid']:8d} {rate:>8} {t['gaps']:6d} "
            f"{t['missing_samples']:8d} {first:>9} {last:>9}"
        )
    for name, count in data["other_topics"].items():
        lines.append(f"{name:22} {count:9d} (not part of the format, not checked)")
    if data["lost"]:
        lines.append(f"lost: {data['lost']['summary']}")
    if data["problems"]:
        lines.append(f"{len(data['problems'])} problem(s):")
        for p in data["problems"]:
            where = (p["topic"] or "file") + (
                f" record {p['record']}" if p["record"] is not None else ""
            )
            lines.append(f"  [{p['kind']}] {where}: {p['message']}")
    return "\n".join(lines)


def _check(args: argparse.Namespace) -> int:
    from ratings.recording.reader import read_recording

    recording = read_recording(args.file, full_validation=True, warn=False)
    data = report(recording, unblinded=args.unblinded)
    status = EXIT_CLEAN if recording.clean else EXIT_DAMAGED
    try:
        print(json.dumps(data, indent=2) if args.json else _text(data), flush=True)
    except BrokenPipeError:  # the reader (``| head``) has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no error at exit
    return status
