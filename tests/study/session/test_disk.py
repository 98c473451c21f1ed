"""A full or read-only disk: one clear line instead of a traceback, and no attempt used up by a
disk that has no room for the drive (issue 22, item 6). The disks are real small tmpfs mounts."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from cuelab.cli import main
from study.session.runner import Session, SessionOptions
from study.store.folder import Study
from tests import REPO
from tests.study.session.test_store_lost import FOUR_DRIVES
from tests.study.session_helpers import create_study, enrol_synthetic, quiet, short_manoeuvre


class SmallDisk:
    """A tmpfs of a given size mounted on a folder (lifecycle: mount, remount, unmount)."""

    def __init__(self, where: Path, megabytes: float) -> None:
        self.path = where
        where.mkdir()
        self._mount("-o", f"size={int(megabytes * 1024)}k")

    def _mount(self, *options: str) -> None:
        done = subprocess.run(["mount", "-t", "tmpfs", *options, "tmpfs", str(self.path)],
                              capture_output=True, text=True)
        if done.returncode:
            raise OSError(done.stderr.strip())

    def resize(self, megabytes: float) -> None:
        subprocess.run(["mount", "-o", f"remount,size={int(megabytes * 1024)}k", str(self.path)],
                       check=True)

    def read_only(self) -> None:
        subprocess.run(["mount", "-o", "remount,ro", str(self.path)], check=True)

    def fill(self) -> None:
        """Write a file until the disk is full."""
        with open(self.path / "filler", "wb") as stream:
            try:
                while True:
                    stream.write(b"\0" * (1 << 20))
                    stream.flush()
            except OSError:
                pass

    def unmount(self) -> None:
        subprocess.run(["umount", "-l", str(self.path)], check=False)


def _mount_refusal() -> str | None:
    if os.geteuid() != 0:
        return "mounting a small tmpfs needs root"
    return None


needs_mount = pytest.mark.skipif(_mount_refusal() is not None, reason=str(_mount_refusal()))


@pytest.fixture
def small_disk(tmp_path) -> Iterator:
    disks: list[SmallDisk] = []

    def make(megabytes: float) -> SmallDisk:
        disks.append(SmallDisk(tmp_path / f"disk{len(disks)}", megabytes))
        return disks[-1]

    yield make
    for disk in disks:
        disk.unmount()


@needs_mount
def test_study_init_and_participant_add_on_a_full_disk_say_so_in_one_line(small_disk, tmp_path,
                                                                         capsys):
    disk = small_disk(1)
    source = tmp_path / "four.toml"
    source.write_text(FOUR_DRIVES, encoding="utf-8")
    assert main(["study", "init", str(source), str(disk.path / "s")]) == 0
    disk.fill()
    capsys.readouterr()
    assert main(["study", "init", str(source), str(disk.path / "t")]) == 2
    err = capsys.readouterr().err
    assert "t: the study folder could not be created (No space left on device" in err
    assert err.count("\n") == 1 and not [p for p in disk.path.iterdir() if "t" in p.name[:2]]
    assert main(["participant", "add", str(disk.path / "s"), "P01"]) == 2
    err = capsys.readouterr().err
    assert "study.db: the disk is full" in err and err.count("\n") == 1


@needs_mount
def test_a_read_only_study_database_is_named_as_such(small_disk, tmp_path, capsys):
    disk = small_disk(4)
    source = tmp_path / "four.toml"
    source.write_text(FOUR_DRIVES, encoding="utf-8")
    folder = disk.path / "s"
    assert main(["study", "init", str(source), str(folder)]) == 0
    assert main(["participant", "add", str(folder), "S01", "--synthetic"]) == 0
    disk.read_only()
    capsys.readouterr()
    for command in (["participant", "add", str(folder), "P02"],
                    ["session", "run", str(folder), "S01", "--synthetic", "--fast"]):
        assert main(command) == 2
        err = capsys.readouterr().err
        assert err.startswith("cuelab: error: ") and err.count("\n") == 1, err
        assert "read-only" in err, err


@needs_mount
def test_a_disk_without_room_for_the_drive_pauses_the_session_before_it(small_disk, tmp_path,
                                                                       capsys):
    disk = small_disk(6)
    source = tmp_path / "four.toml"
    source.write_text(FOUR_DRIVES, encoding="utf-8")
    folder = disk.path / "s"
    assert main(["study", "init", str(source), str(folder)]) == 0
    assert main(["participant", "add", str(folder), "S01", "--synthetic"]) == 0
    assert main(["study", "prepare", str(folder)]) == 0
    capsys.readouterr()
    for _ in range(2):  # a retry is refused the same way: no attempt is ever used
        assert main(["session", "resume", str(folder), "S01", "--synthetic", "--fast"]) == 1
        out = capsys.readouterr().out
        assert "SESSION PAUSED before trial Z: the disk of" in out and "MB free" in out
    with Study.open(folder) as study:
        assert {t.status for t in study.trials("S01")} == {"planned"}
        assert [e["kind"] for e in study.events("S01")].count("disk_space_low") == 2
    disk.resize(60)
    assert main(["session", "resume", str(folder), "S01", "--synthetic", "--fast"]) == 0
    with Study.open(folder) as study:
        assert [(t.status, t.attempt) for t in study.trials("S01")] == [("completed", 1)] * 4


@needs_mount
@pytest.mark.slow
def test_a_disk_that_fills_during_a_real_time_drive_stops_the_session(small_disk):
    disk = small_disk(12)
    study = create_study(disk.path / "study", FOUR_DRIVES)
    enrol_synthetic(study, "S01")
    directory = study.directory
    study.close()
    runner = "\n".join([
        "import sys",
        "from study.session.runner import SessionOptions, run_session",
        "from tests.study.session_helpers import short_manoeuvre",
        "options = SessionOptions(synthetic=True, progress=False, live_interval_s=0,",
        "                         load_manoeuvre=short_manoeuvre)",
        "result = run_session(sys.argv[1], 'S01', options, resume=sys.argv[2] == 'resume')",
        "print('ended', result.stopped, flush=True)",
    ])
    environment = {**os.environ, "PYTHONUNBUFFERED": "1"}
    session = subprocess.Popen([sys.executable, "-c", runner, str(directory), "run"], cwd=REPO,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                               env=environment)
    seen = ""
    while "--- trial 2/" not in seen:
        line = session.stdout.readline()
        assert line, seen
        seen += line
    time.sleep(0.5)  # the second drive is recording
    disk.fill()
    rest, _ = session.communicate(timeout=120)
    output = seen + rest
    assert "SESSION STOPPED in trial Z: the recording could not be written" in output, output
    assert "Traceback" not in output
    (disk.path / "filler").unlink()
    with Study.open(directory) as study, Session(study, "S01", SessionOptions(
            synthetic=True, progress=False, live_interval_s=0,
            load_manoeuvre=short_manoeuvre), output=quiet()) as resumed:
        result = resumed.run(resume=True)
    assert result.stopped == "completed"
    with Study.open(directory) as study:
        completed = [t.index for t in study.trials("S01") if t.status == "completed"]
        assert completed == [1, 2, 3, 4]
        first_attempt = next(t for t in study.trials("S01") if t.index == 2)
        # the store could not record the abort on the full disk either: on resume the attempt
        # counts as interrupted, and its partial recording is kept and journalled
        assert first_attempt.status == "repeated"
        partial = next(e for e in study.events("S01") if e["kind"] == "partial_recording")
        assert partial["trial"] == first_attempt.id and (directory / partial["file"]).is_file()
    assert "the store could not record the abort either" in output
