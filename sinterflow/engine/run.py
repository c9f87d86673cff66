"""One engine run in its own directory: launch, time out, and report failures with the log."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from sinterflow.engine.profile import Engine
from sinterflow.errors import EngineError

LOG_NAME = "log.liggghts"
SCREEN_NAME = "engine.out"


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


def run_deck(engine: Engine, run_dir: Path, deck_name: str, *, timeout_s: float) -> RunResult:
    """Run `engine -in deck_name` in run_dir; raise EngineError on crash or timeout."""
    run_dir = Path(run_dir)
    screen = run_dir / SCREEN_NAME
    started = time.perf_counter()
    with open(screen, "w") as out:
        try:
            proc = subprocess.Popen([engine.path, "-in", deck_name, "-log", LOG_NAME, "-echo", "none"],
                                    cwd=run_dir, stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        except OSError as exc:
            raise EngineError(f"The engine {engine.path} could not be started ({exc}).", run_dir=run_dir,
                              fix="run `sinterflow engine build`, or correct SINTERFLOW_LIGGGHTS.") from exc
        try:
            returncode = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            _kill(proc)
            raise EngineError(f"The engine run hung: it did not finish within {timeout_s:g} s.", run_dir=run_dir,
                              fix="raise engine.timeout_s in the config (or --timeout) if the run is just long; "
                                  f"otherwise read {run_dir / LOG_NAME}.") from None
        except BaseException:
            _kill(proc)
            raise
    wall = time.perf_counter() - started
    if returncode != 0:
        how = f"was killed by signal {-returncode}" if returncode < 0 else f"exited with code {returncode}"
        raise EngineError(f"The engine run {how}. Its last lines:\n{log_tail(run_dir)}\n", run_dir=run_dir,
                          fix="correct the parameter the engine names above; if it is a crash of the engine "
                              "itself, rebuild it with `sinterflow engine build --force`.")
    text = (run_dir / LOG_NAME).read_text(errors="replace") if (run_dir / LOG_NAME).is_file() else ""
    if "ERROR" in text:
        raise EngineError(f"The engine reported an error. Its last lines:\n{log_tail(run_dir)}\n", run_dir=run_dir,
                          fix="correct the input the engine names above.")
    return RunResult(run_dir, wall, run_dir / LOG_NAME)


def _kill(proc: subprocess.Popen) -> None:
    """Kill the engine and its process group."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        proc.kill()
    proc.wait()
