"""Shared fixtures: the built engine, the shipped measured data, fake engines for failure tests."""

from __future__ import annotations

import contextlib
import os
import stat
from pathlib import Path

import pytest

from sinterflow.paths import PROJECT_DIR

NECK_DATA = (PROJECT_DIR / "data" / "neck_growth").resolve()
EXP91D = NECK_DATA / "raw" / "PA12_virgin_R32.10um_exp91D.csv"


@pytest.fixture(scope="session")
def engine():
    """The LIGGGHTS engine with the sintering model; fails (not skips) when it has not been built."""
    from sinterflow.engine.profile import find_engine

    return find_engine()


@pytest.fixture
def fake_engine(tmp_path):
    """Factory: an executable that answers -h like LIGGGHTS and then runs the given shell body."""

    def make(body: str) -> Path:
        path = tmp_path / "fake_liggghts"
        path.write_text(
            "#!/bin/sh\n"
            'if [ "$1" = "-h" ]; then echo "LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, fake)"; '
            "echo sintering; exit 0; fi\n" + body + "\n"
        )
        path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        return path

    return make


@pytest.fixture
def clean_env(monkeypatch, tmp_path):
    """No engine override and an empty cache."""
    monkeypatch.delenv("SINTERFLOW_LIGGGHTS", raising=False)
    monkeypatch.setenv("SINTERFLOW_HOME", str(tmp_path / "home"))
    return os.environ


@pytest.fixture
def run_cli():
    """Run the installed `sinterflow` console script (a real subprocess); returns CompletedProcess."""
    import shutil
    import subprocess
    import sys

    script = Path(sys.executable).parent / "sinterflow"
    command = str(script) if script.is_file() else shutil.which("sinterflow")
    assert command, "the sinterflow console script is not installed (pip install -e .)"

    def run(*args, timeout: float = 120, env: dict | None = None, cwd: Path | None = None):
        return subprocess.run([command, *map(str, args)], capture_output=True, text=True, timeout=timeout,
                              env=env, cwd=cwd or PROJECT_DIR)

    return run


@contextlib.contextmanager
def dask_processes(tmp_path: Path, workers: int):
    """A real Dask scheduler and `workers` one-thread workers on 127.0.0.1: yields (address, scheduler process,
    worker processes), all stopped afterwards, also when the cluster fails to come up (so that no process of it
    outlives its test)."""
    import json
    import shutil
    import subprocess
    import time

    import distributed  # noqa: F401  (the 'dask' extra, part of the dev install)
    from dask.distributed import Client

    scheduler_file = tmp_path / "scheduler.json"
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    dask = shutil.which("dask") or "dask"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(scheduler_file)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, env=env)]
    try:
        # Dask writes the file in place: it may exist before its JSON is complete
        deadline = time.monotonic() + 60
        address = None
        while address is None:
            try:
                address = json.loads(scheduler_file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                assert time.monotonic() < deadline, "the Dask scheduler wrote no address within 60 s"
                time.sleep(0.05)
        for k in range(workers):
            procs.append(subprocess.Popen([dask, "worker", address, "--nthreads", "1", "--nworkers", "1",
                                           "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{k}"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(workers, timeout=60)
        yield address, procs[0], procs[1:]
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def child_processes() -> set[int]:
    """The processes whose parent is this one, zombies included (from /proc)."""
    mine, found = os.getpid(), set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as handle:
                fields = handle.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == mine:
            found.add(int(entry))
    return found
