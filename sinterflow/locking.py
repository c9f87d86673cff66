"""One writer per output directory: an exclusive lock that dies with its holder, and a claim on the directory.

The lock is `flock` on DIR/.lock, opened close-on-exec (engines never inherit it) and closed first thing
in forked worker processes (executors.py), so it is held by exactly one process and released by the kernel
the moment that process ends, however it ends (kill -9 included): a lock whose holder is gone is simply
free and is taken over.  The lock file records pid, host and the holder's start time so that the message
names the writer, and a pid reused by an unrelated process is not mistaken for it.

A directory belongs to sinterflow when it holds sinterflow's marker file (DIR/.sinterflow.json, written
when sinterflow first claims it) or holds nothing but names the command writes itself; anything else is
refused, so that nothing sinterflow did not write is ever overwritten or deleted.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from collections.abc import Iterable
from pathlib import Path

from sinterflow.errors import OutputError
from sinterflow.fileio import output_error, write_json

LOCK_NAME = ".lock"
MARKER_NAME = ".sinterflow.json"
_HELD: set[int] = set()  # descriptors of the locks this process holds


def close_inherited_locks() -> None:
    """In a forked child: close the lock descriptors inherited from the parent, so that only it holds them.

    (Closing, not unlocking: flock belongs to the shared open file, and the parent keeps it.)
    """
    for fd in list(_HELD):
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD.clear()


def process_start_ticks(pid: int) -> int | None:
    """Start time of a process in clock ticks since boot (/proc/PID/stat field 22), None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # the command name (field 2) may hold spaces and parentheses: split after its last ')'
    fields = text[text.rindex(")") + 2:].split()
    return int(fields[19])


def holder_record() -> dict:
    """What a lock file records about its holder (this process)."""
    return {"pid": os.getpid(), "host": os.uname().nodename, "start_ticks": process_start_ticks(os.getpid()),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def holder_alive(record: dict) -> bool | None:
    """True/False when the recorded holder runs on this host (pid and start time match), None if unknown."""
    if (record.get("host") != os.uname().nodename or not isinstance(record.get("pid"), int)
            or not Path("/proc/self/stat").is_file()):
        return None
    ticks = process_start_ticks(record["pid"])
    return ticks is not None and (record.get("start_ticks") is None or ticks == record["start_ticks"])


def _processes_holding(path: Path) -> list[int]:
    """Pids of this user's processes with path open (a lock held by a process its recorded holder left)."""
    target = os.path.realpath(path)
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            links = [os.readlink(fd) for fd in (entry / "fd").iterdir()]
        except OSError:
            continue
        if target in links:
            found.append(int(entry.name))
    return sorted(found)


def describe(record: dict) -> str:
    """'sinterflow calibrate (pid N on HOST, started T)' from a lock record."""
    if not record.get("command"):
        return f"an older sinterflow ({record['legacy']})" if record.get("legacy") else "another process"
    return (f"sinterflow {record['command']} (pid {record.get('pid', '?')} on {record.get('host', '?')}, "
            f"started {record.get('started', '?')})")


class DirectoryLock:
    """An exclusive, non-blocking lock on one output directory, held by this process only."""

    def __init__(self, directory: str | Path, command: str):
        self.directory = Path(directory)
        self.command = command
        self.path = self.directory / LOCK_NAME
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def acquire(self) -> None:
        """Take the lock or raise OutputError naming the writer that holds it."""
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise output_error(self.path, exc) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            record = _read_record(fd)
            os.close(fd)
            raise self._busy(record) from None
        record = {**holder_record(), "command": self.command}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        except OSError as exc:
            os.close(fd)
            raise output_error(self.path, exc) from None
        self._fd = fd
        _HELD.add(fd)

    def _busy(self, record: dict) -> OutputError:
        name = describe(record) if record else "another process"
        if record and holder_alive(record) is False:
            others = _processes_holding(self.path)
            left = f"process(es) {', '.join(map(str, others))}" if others else "a process it started"
            return OutputError(
                f"{self.directory}: the lock of this directory is still held by {left}, although the writer that "
                f"took it, {name}, has ended.",
                fix=f"stop {('them: kill ' + ' '.join(map(str, others))) if others else 'them'}, then run the "
                    "command again (with --resume for a calibration); nothing computed is lost.")
        return OutputError(f"{self.directory}: another writer, {name}, is writing this directory.",
                           fix="wait for it to finish, or choose another --output.")

    def release(self) -> None:
        """Give the lock up (the lock file stays: removing it would race with a new holder)."""
        if self._fd is not None:
            _HELD.discard(self._fd)
            try:
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            finally:
                os.close(self._fd)
                self._fd = None

    def __enter__(self) -> DirectoryLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _read_record(fd: int) -> dict:
    try:
        text = os.pread(fd, 4096, 0).decode(errors="replace").strip()
    except OSError:
        return {}
    if text.startswith("{"):
        try:
            value = json.loads(text)
            return value if isinstance(value, dict) else {}
        except ValueError:
            return {}
    # a lock written by an older sinterflow: "pid N"
    return {"command": None, "legacy": text} if text else {}


def claim_directory(directory: str | Path, command: str, own_names: Iterable[str] = (),
                    signature: Iterable[str] = ()) -> DirectoryLock:
    """Create or reuse an output directory for `command`: lock it, refuse one that sinterflow did not create.

    own_names are the top-level names the command itself writes: a directory without the marker (from a
    sinterflow older than it) is accepted when it holds only those, among them one of `signature` (the
    file that proves a finished or started run, e.g. run.json).  Returns the held lock; the caller releases it.
    """
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise OutputError(f"{directory}: the output path exists and is not a directory.",
                          fix="give --output a new or existing directory.")
    own_names, signature = set(own_names), set(signature)
    if directory.is_dir():
        # checked before the lock file is created: nothing is written into a foreign directory
        _check_ownership(directory, command, own_names, signature, claim=False)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(directory, exc) from None
    lock = DirectoryLock(directory, command)
    lock.acquire()
    try:
        _check_ownership(directory, command, own_names, signature, claim=True)
    except BaseException:
        lock.release()
        raise
    return lock


def _check_ownership(directory: Path, command: str, own_names: set[str], signature: set[str], *,
                     claim: bool) -> None:
    marker = directory / MARKER_NAME
    entries = {p.name for p in directory.iterdir()} - {LOCK_NAME, MARKER_NAME}
    if marker.is_file():
        try:
            record = json.loads(marker.read_text())
        except (OSError, ValueError):
            record = None
        if not isinstance(record, dict) or "command" not in record:
            raise OutputError(f"{marker} is not a sinterflow marker file (it is damaged or was not written by "
                              "sinterflow).", fix="choose another --output, or restore the file.")
        if record["command"] != command and entries:
            raise OutputError(f"{directory} holds the results of `sinterflow {record['command']}`, not of "
                              f"`sinterflow {command}`.", fix="choose another --output for this command.")
        return
    entries = {n for n in entries if not _own_temporary(n)}
    foreign = sorted(n for n in entries if n not in own_names)
    if not foreign and entries and signature and not entries & signature:
        foreign = sorted(entries)  # names sinterflow uses, but not a directory of one of its runs
    if foreign:
        shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise OutputError(f"{directory} is not empty and was not created by sinterflow (it holds {shown}); "
                          "sinterflow never writes into, or deletes from, a directory it did not create.",
                          fix="choose a new or empty --output directory.")
    if claim:
        write_json(marker, {"command": command, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                            "note": "this directory was created by sinterflow; it deletes only files it wrote"})


def _own_temporary(name: str) -> bool:
    """A temporary of sinterflow's atomic writer (.NAME.XXXXXXXX.tmp)."""
    return name.startswith(".") and name.endswith(".tmp")
