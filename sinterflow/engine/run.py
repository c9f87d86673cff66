"""One engine run in its own directory: launch, time out, and report failures with the log."""

from __future__ import annotations

import ctypes
import errno
import json
import os
import re
import select
import shutil
import signal
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from sinterflow.engine.profile import Engine
from sinterflow.errors import EngineError
from sinterflow.fileio import write_json

LOG_NAME = "log.liggghts"
SCREEN_NAME = "engine.out"
LAUNCH_NAME = ".launch.json"    # this run directory's launch: engine pid, deck, outputs (all written by sinterflow)
PR_SET_PDEATHSIG = 1            # linux/prctl.h
_RUNNING: set[int] = set()      # process groups of the engines this process is running now


@dataclass(frozen=True)
class RunResult:
    """What a finished engine run left behind."""

    run_dir: Path
    wall_time_s: float
    log_file: Path


def log_tail(run_dir: Path, lines: int = 12) -> str:
    """The last lines the engine wrote (log file, else screen output)."""
    for name in (LOG_NAME, SCREEN_NAME):
        path = run_dir / name
        if path.is_file() and path.stat().st_size:
            text = path.read_text(errors="replace").strip().splitlines()
            return "\n".join(text[-lines:])
    return "(the engine wrote nothing)"


# OpenMPI's mpirun on a shared machine: no core binding (other jobs share the cores), more ranks than
# cores allowed, waiting ranks yield their core instead of spinning (measured on the shared 2-core machine:
# an 8000-particle block on 2 ranks took 12.2 s of engine loop spinning, 1.8 s yielding), and (only when
# sinterflow runs as root, as in containers and CI) root allowed.
MPIRUN_FLAGS = ("--bind-to", "none", "--oversubscribe", "--mca", "mpi_yield_when_idle", "1")
MPIRUN_ROOT_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}


def launch_command(engine: Engine, deck_name: str, ranks: int = 1) -> tuple[list[str], dict[str, str] | None]:
    """The engine's command line and environment (None: inherited): `mpirun -np N ...` for an MPI engine."""
    args = [engine.path, "-in", deck_name, "-log", LOG_NAME, "-echo", "none"]
    if not isinstance(ranks, int) or isinstance(ranks, bool) or ranks < 1:
        raise EngineError(f"The number of MPI ranks must be a whole number >= 1, not {ranks!r}.",
                          fix="give ranks=1 (serial) or more (needs the MPI engine).")
    if not engine.mpi:
        if ranks > 1:
            raise EngineError(f"{ranks} MPI ranks were asked for, but the engine {engine.path} is a serial "
                              "binary (it runs on one process only).",
                              fix="build the MPI engine with `sinterflow engine build --mpi` and use it "
                                  "(find_engine(mpi=True), or SINTERFLOW_LIGGGHTS_MPI / --engine), or run on 1 rank.")
        return args, None
    mpirun = shutil.which("mpirun")
    if mpirun is None:
        raise EngineError(f"The engine {engine.path} is an MPI binary, but mpirun is not installed.",
                          fix="`apt-get install openmpi-bin libopenmpi-dev` (as root), or use the serial engine.")
    env = dict(os.environ)
    if os.geteuid() == 0:
        env.update(MPIRUN_ROOT_ENV)
    return [mpirun, "-np", str(ranks), *MPIRUN_FLAGS, *args], env


def run_deck(engine: Engine, run_dir: Path, deck_name: str, *, timeout_s: float, ranks: int = 1,
             outputs: Sequence[str] = ()) -> RunResult:
    """Run `engine -in deck_name` in run_dir (on `ranks` MPI ranks); raise EngineError on crash, timeout or a
    missing output.

    outputs are the files the deck makes the engine write: sinterflow's own copies from an earlier launch
    in run_dir are removed first (after stopping an engine of that launch that outlived its parent), and
    each must exist afterwards, so that a result is never parsed from a file this launch did not write.
    """
    run_dir = Path(run_dir)
    command, env = launch_command(engine, deck_name, ranks)
    screen = run_dir / SCREEN_NAME
    stop_orphan(run_dir)
    for name in (LOG_NAME, SCREEN_NAME, *outputs):
        (run_dir / name).unlink(missing_ok=True)
    started = time.perf_counter()
    with open(screen, "w") as out:
        try:
            # checked here: behind the watch below, the shell would report it instead of Popen
            program = command[0] if os.sep in command[0] else (shutil.which(command[0]) or command[0])
            if not os.access(program, os.X_OK) or os.path.isdir(program):
                raise FileNotFoundError(errno.ENOENT if not os.path.exists(program) else errno.EACCES,
                                        "not an executable file", program)
            watched, preexec = _die_with_parent(command, os.getpid())
            proc = subprocess.Popen(watched, cwd=run_dir, stdout=out, stderr=subprocess.STDOUT, env=env,
                                    stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=preexec)
        except OSError as exc:
            raise EngineError(f"The engine {engine.path} could not be started ({exc}).", run_dir=run_dir,
                              fix="run `sinterflow engine build`, or correct SINTERFLOW_LIGGGHTS.") from exc
        _RUNNING.add(proc.pid)
        try:
            _record_launch(run_dir, proc.pid, deck_name, outputs)
            returncode = _wait(proc, timeout_s)
        except subprocess.TimeoutExpired:
            _kill(proc)
            raise EngineError(f"The engine run hung: it did not finish within {timeout_s:g} s.", run_dir=run_dir,
                              fix="raise engine.timeout_s in the config (or --timeout) if the run is just long; "
                                  f"otherwise read {run_dir / LOG_NAME}.") from None
        except BaseException:
            _kill(proc)
            raise
        finally:
            _RUNNING.discard(proc.pid)
    wall = time.perf_counter() - started
    if returncode != 0 and engine.mpi:
        _raise_rank_error(run_dir, deck_name, ranks)
    if returncode != 0:
        how = f"was killed by signal {-returncode}" if returncode < 0 else f"exited with code {returncode}"
        tail = log_tail(run_dir)
        fix = ("correct the parameter the engine names above; if it is a crash of the engine itself, rebuild it "
               "with `sinterflow engine build --force`.")
        if "Lost atoms" in tail:
            fix = ("particles left the box: the run became unstable, which a time step too large for the contacts "
                   "does (lower timestep_fraction, or bed.timestep_fraction for a powder bed; the defaults are "
                   "stable); read the log in that directory.")
        raise EngineError(f"The engine run {how}. Its last lines:\n{tail}\n", run_dir=run_dir, fix=fix)
    text = (run_dir / LOG_NAME).read_text(errors="replace") if (run_dir / LOG_NAME).is_file() else ""
    if "ERROR" in text:
        raise EngineError(f"The engine reported an error. Its last lines:\n{log_tail(run_dir)}\n", run_dir=run_dir,
                          fix="correct the input the engine names above.")
    missing = [name for name in outputs if not (run_dir / name).is_file()]
    if missing:
        raise EngineError(f"The engine exited normally but did not write {', '.join(missing)}. Its last lines:\n"
                          f"{log_tail(run_dir)}\n", run_dir=run_dir,
                          fix="check that the engine is LIGGGHTS with the sintering model (sinterflow engine "
                              "info) and read the deck in that directory.")
    return RunResult(run_dir, wall, run_dir / LOG_NAME)


def _wait(proc: subprocess.Popen, timeout_s: float) -> int:
    """The engine's return code, the moment it ends; subprocess.TimeoutExpired after timeout_s.

    Popen.wait(timeout) polls with sleeps growing to 50 ms, so a launch ended on average 25 ms after the
    engine did (a calibration's 85 launches, a pair's one); a pidfd wakes up when the process ends."""
    try:
        fd = os.pidfd_open(proc.pid)
    except (AttributeError, OSError):  # not Linux >= 5.3, or the process is already gone and reaped
        return proc.wait(timeout=timeout_s)
    try:
        ready, _, _ = select.select([fd], [], [], timeout_s)
    finally:
        os.close(fd)
    if not ready:
        raise subprocess.TimeoutExpired(proc.args, timeout_s)
    return proc.wait()


_libc = None
# `setpriv --pdeathsig KILL` (util-linux) arms the death signal and execs a POSIX shell, which goes on to the
# engine only while its parent is still the launching process (a parent that died before the signal was armed
# has no signal to send); every exec keeps the armed signal and the process id.
_WATCH_SCRIPT = '[ "$PPID" = "$0" ] || exit 1; exec "$@"'
_watch_tools: tuple[str, str] | None | bool = False


def _die_with_parent(command: list[str], parent: int) -> tuple[list[str], object]:
    """(command, preexec_fn) that make the engine get SIGKILL when the process that launched it dies (even by
    kill -9).

    A preexec_fn makes Python fork the whole interpreter and run Python code in the child: measured 20 ms per
    launch in a calibration's process (156 MB resident), against 0.5 ms for the vfork Python uses without one.
    So the death signal is armed by setpriv in the child instead, where setpriv and /bin/sh exist."""
    global _watch_tools
    if _watch_tools is False:
        setpriv, sh = shutil.which("setpriv"), "/bin/sh"
        _watch_tools = (setpriv, sh) if setpriv and os.access(sh, os.X_OK) else None
    if _watch_tools:
        setpriv, sh = _watch_tools
        return [setpriv, "--pdeathsig", "KILL", "--", sh, "-c", _WATCH_SCRIPT, str(parent), *command], None
    return command, _preexec_die_with_parent(parent)


def _preexec_die_with_parent(parent: int):
    """The same as a preexec_fn, where setpriv is missing."""
    global _libc
    if _libc is None:
        try:
            _libc = ctypes.CDLL(None, use_errno=True)
            _libc.prctl  # noqa: B018  (resolved here, in the parent, not in the forked child)
        except (OSError, AttributeError):
            _libc = False
    prctl = _libc.prctl if _libc else None

    def preexec() -> None:
        if prctl is not None:
            prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != parent:  # the parent died before prctl took effect
            os._exit(1)

    return preexec


def _record_launch(run_dir: Path, pid: int, deck_name: str, outputs: Sequence[str]) -> None:
    from sinterflow.locking import process_start_ticks

    write_json(run_dir / LAUNCH_NAME, {"pid": pid, "host": os.uname().nodename,
                                       "start_ticks": process_start_ticks(pid), "deck": deck_name,
                                       "files": [deck_name, LOG_NAME, SCREEN_NAME, *outputs]})


def _read_launch(run_dir: Path) -> dict:
    try:
        record = json.loads((run_dir / LAUNCH_NAME).read_text())
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def stop_orphan(run_dir: Path, wait_s: float = 10.0) -> None:
    """Kill an engine of an earlier launch in run_dir that is still running (its parent died), and wait for it."""
    from sinterflow.locking import process_start_ticks

    record = _read_launch(run_dir)
    pid = record.get("pid")
    if not isinstance(pid, int) or record.get("host") != os.uname().nodename:
        return
    ticks = process_start_ticks(pid)
    if ticks is None or ticks != record.get("start_ticks"):
        return  # gone, or the pid now belongs to another process
    try:
        os.killpg(pid, signal.SIGKILL)  # the engine leads its own process group (start_new_session)
    except (ProcessLookupError, PermissionError):
        return
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline and process_start_ticks(pid) == ticks and not _zombie(pid):
        time.sleep(0.01)


def _zombie(pid: int) -> bool:
    """A process that has ended but not been reaped by its parent yet (it writes nothing any more)."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return text[text.rindex(")") + 2:].startswith("Z")


def remove_run_files(run_dir: Path) -> None:
    """Remove the files sinterflow's launches wrote in run_dir (its launch record lists them)."""
    run_dir = Path(run_dir)
    record = _read_launch(run_dir)
    stop_orphan(run_dir)
    for name in record.get("files", []):
        if isinstance(name, str) and "/" not in name and name not in ("", ".", ".."):
            (run_dir / name).unlink(missing_ok=True)
    (run_dir / LAUNCH_NAME).unlink(missing_ok=True)


def kill_running_engines() -> None:
    """Kill the process group of every engine this process is running (from a signal handler)."""
    for pgid in list(_RUNNING):
        try:
            os.killpg(pgid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def _raise_rank_error(run_dir: Path, deck_name: str, ranks: int) -> None:
    """LIGGGHTS' 'processors != physical processors' (any rank's) as one paragraph; nothing if it is not that."""
    screen = run_dir / SCREEN_NAME
    text = screen.read_text(errors="replace") if screen.is_file() else ""
    if "Specified processors != physical processors" not in text:
        return
    grid = re.search(r"^\s*processors\s+(.+?)\s*$", (run_dir / deck_name).read_text(errors="replace"), re.M)
    asked = grid.group(1) if grid else "(not found)"
    raise EngineError(f"The deck {deck_name} fixes the MPI processor grid to `processors {asked}`, which does not "
                      f"match the {ranks} rank(s) the engine was launched on (LIGGGHTS: 'Specified processors != "
                      "physical processors'); nothing was computed.", run_dir=run_dir,
                      fix="launch as many ranks as the grid's product, or use `processors * 1 1` (or `* * *`) to "
                          "let LIGGGHTS split the domain for any number of ranks.")


def _kill(proc: subprocess.Popen) -> None:
    """Kill the engine, its process group and every process it started (mpirun gives its ranks groups of their own)."""
    ranks = _descendants(proc.pid)
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        proc.kill()
    for pid in ranks:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    proc.wait()


def _descendants(pid: int) -> list[int]:
    """Process ids of every descendant of pid (from /proc; empty where there is no /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").glob("[0-9]*/stat"):
        try:
            stat = entry.read_text()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()  # after "pid (comm) ": state ppid ...
        children.setdefault(int(fields[1]), []).append(int(entry.parent.name))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found
