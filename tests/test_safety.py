"""Data safety with real processes: sinterflow never deletes what it did not write, never parses an output its
run did not write, and a calibration killed by SIGTERM or SIGKILL leaves no process behind and resumes."""

from __future__ import annotations

import csv
import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from sinterflow.locking import process_start_ticks

from .conftest import EXP91D
from .test_calibration import _results, small_config

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "pa12_virgin.yaml"
# a pair run that lasts: the shipped pair comes to rest at 6.2 s and its engine stops there (0.05 s of engine,
# over before a test could see it run); at a thousandth of its fluidity the pair never rests within 3,000 s
LONG_RUN = ("--t-end", "3000", "--fluidity", "2.7e-8")


def _cli(*args, **kwargs) -> subprocess.Popen:
    """`sinterflow ARGS` as a real process in its own session."""
    return subprocess.Popen([sys.executable, "-m", "sinterflow.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, **kwargs)


def _finish(proc: subprocess.Popen, timeout: float = 300) -> tuple[int, str]:
    _, err = proc.communicate(timeout=timeout)
    return proc.returncode, err


def _alive(pid: int, ticks: int) -> bool:
    if process_start_ticks(pid) != ticks:
        return False
    stat = Path(f"/proc/{pid}/stat").read_text()
    return not stat[stat.rindex(")") + 2:].startswith("Z")


def _descendants(root: int) -> dict[int, tuple[int, str]]:
    """{pid: (start ticks, command line)} of every process below root."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2:].split()
            parents[int(entry.name)] = (int(fields[1]), int(fields[19]), cmd)
    found, frontier = {}, [root]
    while frontier:
        parent = frontier.pop()
        for pid, (ppid, ticks, cmd) in parents.items():
            if ppid == parent and pid not in found:
                found[pid] = (ticks, cmd)
                frontier.append(pid)
    return found


def _wait_gone(family: dict[int, tuple[int, str]], timeout: float = 15) -> list[str]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        left = [cmd for pid, (ticks, cmd) in family.items() if _alive(pid, ticks)]
        if not left:
            return []
        time.sleep(0.05)
    return left


def _wait_for(predicate, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def _one_paragraph(err: str) -> None:
    assert "Traceback" not in err and err.startswith("Error: ") and err.strip().count("\n") == 0, err


@pytest.fixture(scope="module")
def finished(tmp_path_factory, engine) -> tuple[Path, Path]:
    """(config, directory) of one finished one-iteration calibration, copied by the tests that damage it."""
    base = tmp_path_factory.mktemp("finished")
    config = small_config(base, num_samples=4, max_iterations=1, t_end=4.0)
    code, err = _finish(_cli("calibrate", config, "-o", base / "cal", "--jobs", "1", "--quiet"))
    assert code == 0, err
    return config, base / "cal"


# ----------------------------------------------------------------------------- directories sinterflow did not create


@pytest.mark.parametrize("command", ["simulate", "calibrate", "batch"])
def test_a_foreign_non_empty_directory_is_refused(tmp_path, command):
    """A directory with files sinterflow did not write is refused before any engine run and left untouched."""
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    (out / "summary.json").write_text("{}")
    table = tmp_path / "table.csv"
    table.write_text("fluidity\n3e-5\n")
    args = {"simulate": ["simulate", CONFIG], "calibrate": ["calibrate", small_config(tmp_path)],
            "batch": ["batch", CONFIG, table]}[command]
    code, err = _finish(_cli(*args, "--output", out), timeout=60)
    assert code == 5
    _one_paragraph(err)
    assert "not created by sinterflow" in err and "notes.txt" in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "summary.json"]
    assert (out / "notes.txt").read_text() == "my notes" and (out / "summary.json").read_text() == "{}"


@pytest.mark.parametrize("command,name", [("calibrate", "config.yaml"), ("simulate", "curve.csv")])
def test_a_user_file_with_a_name_sinterflow_uses_is_not_taken_for_its_own(tmp_path, command, name):
    """A directory holding only a user's file that happens to bear one of sinterflow's names is refused."""
    out = tmp_path / "mine"
    out.mkdir()
    (out / name).write_text("the user's")
    args = ["calibrate", small_config(tmp_path)] if command == "calibrate" else ["simulate", CONFIG]
    code, err = _finish(_cli(*args, "--output", out), timeout=60)
    assert code == 5 and "not created by sinterflow" in err
    _one_paragraph(err)
    assert [p.name for p in out.iterdir()] == [name] and (out / name).read_text() == "the user's"


def test_an_output_path_that_is_a_file(tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    code, err = _finish(_cli("simulate", CONFIG, "--output", target), timeout=60)
    assert code == 5 and "not a directory" in err
    _one_paragraph(err)
    assert target.read_text() == "x"


@pytest.mark.engine
def test_restart_if_changed_deletes_only_what_sinterflow_wrote(tmp_path, finished):
    """--resume --restart-if-changed on a changed config: sinterflow's files are replaced, the user's stay."""
    config, out = tmp_path / "config.yaml", tmp_path / "cal"
    shutil.copyfile(finished[0], config)
    shutil.copytree(finished[1], out)
    before = (out / "iter_000" / "samples.csv").read_text()
    mine = {out / "notes.txt": "top", out / "iter_000" / "my_fit.py": "inside an iteration",
            out / "iter_000" / "simulations" / "keep.json": "{}", out / "prediction" / "mine.dat": "engine dir"}
    for path, text in mine.items():
        path.write_text(text)
    raw = yaml.safe_load(config.read_text())
    raw["calibration"]["seed"] = 1234
    config.write_text(yaml.safe_dump(raw))
    code, err = _finish(_cli("calibrate", config, "-o", out, "--jobs", "1", "--quiet", "--resume",
                             "--restart-if-changed"))
    assert code == 0, err
    for path, text in mine.items():
        assert path.read_text() == text, f"{path} was touched"
    assert (out / "iter_000" / "samples.csv").read_text() != before          # a new calibration (new seed)
    assert json.loads((out / "run.json").read_text())["config_sha256"] == \
        __import__("hashlib").sha256(config.read_bytes()).hexdigest()
    assert len(list((out / "iter_000" / "simulations").glob("sample_*.json"))) == 4


# ----------------------------------------------------------------------------- the lock


def test_lock_of_a_dead_writer_is_taken_over(tmp_path, engine):
    """A lock file left by a writer that has ended (its pid gone, or reused by another process) is taken over."""
    out = tmp_path / "sim"
    code, err = _finish(_cli("simulate", CONFIG, "-o", out), timeout=120)
    assert code == 0, err
    # the recorded holder: this very pid with another start time, i.e. a reused pid
    record = {"pid": os.getpid(), "host": os.uname().nodename, "start_ticks": 1, "command": "simulate",
              "started": "2026-01-01T00:00:00+0000"}
    (out / ".lock").write_text(json.dumps(record))
    code, err = _finish(_cli("simulate", CONFIG, "-o", out, "--fluidity", "3e-5"), timeout=120)
    assert code == 0, err
    assert json.loads((out / "summary.json").read_text())["parameters"]["fluidity"] == 3e-5
    assert json.loads((out / ".lock").read_text())["command"] == "simulate"


def test_lock_held_by_a_live_writer_is_refused(tmp_path):
    """The second writer gets one paragraph naming the first (command, pid, host, start time)."""
    out = tmp_path / "sim"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, json, os, sys, time\n"
        "from sinterflow.locking import DirectoryLock\n"
        f"lock = DirectoryLock({str(out)!r}, 'calibrate'); lock.acquire(); print('held', flush=True)\n"
        "time.sleep(60)\n")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        for args in (["simulate", CONFIG], ["calibrate", small_config(tmp_path)]):
            code, err = _finish(_cli(*args, "-o", out), timeout=60)
            assert code == 5
            _one_paragraph(err)
            assert f"sinterflow calibrate (pid {holder.pid} on {os.uname().nodename}" in err
    finally:
        holder.kill()
        holder.wait()
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


def test_lock_left_to_a_process_of_a_dead_writer_names_it(tmp_path):
    """flock still held by a process the recorded (dead) writer left behind: named, with the fix."""
    out = tmp_path / "cal"
    out.mkdir()
    dead = subprocess.Popen(["true"])
    dead.wait()
    record = {"pid": dead.pid, "host": os.uname().nodename, "start_ticks": 1, "command": "calibrate",
              "started": "2026-01-01T00:00:00+0000"}
    (out / ".lock").write_text(json.dumps(record))
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, sys, time\n"
        f"handle = open({str(out / '.lock')!r}, 'a'); fcntl.flock(handle, fcntl.LOCK_EX); print('held', flush=True)\n"
        "time.sleep(60)\n")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        code, err = _finish(_cli("simulate", CONFIG, "-o", out), timeout=60)
    finally:
        holder.kill()
        holder.wait()
    assert code == 5
    _one_paragraph(err)
    assert "has ended" in err and f"kill {holder.pid}" in err


@pytest.mark.engine
def test_two_simulates_into_one_output(tmp_path, engine):
    """The second simulate into a directory being written is refused; the first's results are its own."""
    slow = tmp_path / "slow_engine.sh"
    slow.write_text("#!/bin/sh\n"
                    f'if [ "$1" = "-h" ]; then exec {engine.path} -h; fi\n'
                    f'sleep 2; exec {engine.path} "$@"\n')
    slow.chmod(0o755)
    out = tmp_path / "sim"
    first = _cli("simulate", CONFIG, "-o", out, "--fluidity", "3e-5", "--engine", slow)
    _wait_for(lambda: (out / ".launch.json").is_file())
    second = _cli("simulate", CONFIG, "-o", out, "--fluidity", "1e-5", "--engine", slow)
    code, err = _finish(second, timeout=60)
    assert code == 5
    _one_paragraph(err)
    assert f"another writer, sinterflow simulate (pid {first.pid}" in err
    code, err = _finish(first, timeout=120)
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["parameters"]["fluidity"] == 3e-5
    rows = [ln for ln in (out / "curve.csv").read_text().splitlines() if ln[0].isdigit()]
    assert abs(float(rows[-1].split(",")[1]) - summary["final_neck_ratio"]) < 1e-9


# ----------------------------------------------------------------------------- outputs this run did not write


@pytest.mark.engine
def test_engine_that_writes_nothing_never_yields_the_previous_curve(tmp_path, engine, fake_engine):
    """A rerun whose engine exits 0 without writing its dump: an error, and no curve left that looks like one."""
    out = tmp_path / "sim"
    code, err = _finish(_cli("simulate", CONFIG, "-o", out), timeout=120)
    assert code == 0, err
    assert (out / "contacts.dump").is_file() and (out / "curve.csv").is_file()
    lazy = fake_engine("echo 'LIGGGHTS (fake): nothing to do'; exit 0")
    code, err = _finish(_cli("simulate", CONFIG, "-o", out, "--fluidity", "3e-5", "--engine", lazy), timeout=60)
    assert code == 3
    assert "did not write contacts.dump" in err and "Traceback" not in err
    for name in ("curve.csv", "summary.json", "curve.png", "contacts.dump"):
        assert not (out / name).exists(), f"{name} of the previous run is still there"


@pytest.mark.engine
def test_an_orphaned_engine_is_stopped_before_its_directory_is_reused(tmp_path, engine):
    """An engine recorded in a run directory that outlived its parent is killed before the next launch there."""
    out = tmp_path / "sim"
    code, err = _finish(_cli("simulate", CONFIG, "-o", out), timeout=120)
    assert code == 0, err
    # an engine-like process of an earlier launch, in its own session, whose parent is gone
    orphan = subprocess.Popen(["sleep", "120"], start_new_session=True)
    launch = json.loads((out / ".launch.json").read_text())
    launch.update(pid=orphan.pid, start_ticks=process_start_ticks(orphan.pid))
    (out / ".launch.json").write_text(json.dumps(launch))
    code, err = _finish(_cli("simulate", CONFIG, "-o", out), timeout=120)
    assert code == 0, err
    assert orphan.wait(timeout=5) == -signal.SIGKILL


@pytest.mark.engine
def test_engine_dies_with_its_parent(tmp_path, engine):
    """kill -9 of `simulate` while the engine runs: the engine (its own session) dies too."""
    out = tmp_path / "sim"
    proc = _cli("simulate", CONFIG, "-o", out, *LONG_RUN)
    _wait_for(lambda: (out / ".launch.json").is_file())
    pid = json.loads((out / ".launch.json").read_text())["pid"]
    ticks = process_start_ticks(pid)
    assert ticks is not None and _alive(pid, ticks), "the engine should be running"
    proc.kill()
    proc.wait()
    assert _wait_gone({pid: (ticks, "engine")}, timeout=5) == []


@pytest.mark.engine
def test_sigterm_of_simulate_stops_its_engine(tmp_path, engine):
    """SIGTERM to `simulate` while the engine runs: exit 143, the engine gone, no curve, no temporary."""
    out = tmp_path / "sim"
    proc = _cli("simulate", CONFIG, "-o", out, *LONG_RUN)
    _wait_for(lambda: (out / ".launch.json").is_file())
    pid = json.loads((out / ".launch.json").read_text())["pid"]
    ticks = process_start_ticks(pid)
    proc.send_signal(signal.SIGTERM)
    code, err = _finish(proc, timeout=30)
    assert code == 143 and "Terminated" in err and "Traceback" not in err, err
    assert _wait_gone({pid: (ticks, "engine")}, timeout=5) == []
    assert not (out / "curve.csv").exists() and not (out / "summary.json").exists()
    assert not list(out.rglob("*.tmp"))


# ----------------------------------------------------------------------------- the calibration store


@pytest.mark.engine
def test_resume_fingerprint_covers_materials_and_overrides(tmp_path, engine, finished, monkeypatch):
    """A changed materials file or --num-samples between runs is refused (no mixing of two models)."""
    from sinterflow import materials
    from sinterflow.calibration.loop import Calibration, Progress
    from sinterflow.config import load_config
    from sinterflow.errors import ConfigError

    config, out = finished[0], tmp_path / "cal"
    shutil.copytree(finished[1], out)
    with pytest.raises(ConfigError, match="num_samples"):
        Calibration(load_config(config), out, engine=engine, resume=True, num_samples=5,
                    progress=Progress(enabled=False)).run()
    changed = yaml.safe_load(materials.MATERIALS_FILE.read_text())
    changed["materials"]["PA12"]["surface_tension"]["value"] *= 1.1
    copy = tmp_path / "materials.yaml"
    copy.write_text(yaml.safe_dump(changed))
    original = materials.load_tables
    monkeypatch.setattr(materials, "MATERIALS_FILE", copy)
    monkeypatch.setattr(materials, "load_tables", lambda path=copy: original(path))
    with pytest.raises(ConfigError, match="materials_sha256, pair_parameters_sha256"):
        Calibration(load_config(config), out, engine=engine, resume=True, progress=Progress(enabled=False)).run()


@pytest.mark.engine
@pytest.mark.parametrize("damage", ["run.json", "posterior.json", "sample", "samples.json"])
def test_a_corrupt_state_file_is_named(tmp_path, finished, damage):
    """A truncated state file of a calibration directory: one paragraph naming it and the fix, no traceback."""
    config, original = finished
    out = tmp_path / "cal"
    shutil.copytree(original, out)
    path = {"run.json": out / "run.json", "posterior.json": out / "iter_000" / "posterior.json",
            "sample": out / "iter_000" / "simulations" / "sample_0002.json",
            "samples.json": out / "iter_000" / "samples.json"}[damage]
    path.write_text(path.read_text()[:40])
    if damage != "posterior.json":
        (out / "iter_000" / "posterior.json").unlink()  # so that the damaged file is read again
    code, err = _finish(_cli("calibrate", config, "-o", out, "--jobs", "1", "--quiet", "--resume"))
    assert code == 2
    _one_paragraph(err)
    assert str(path) in err and "corrupt" in err and "Fix:" in err


@pytest.mark.engine
def test_iterations_without_run_json_are_not_trusted(tmp_path, finished):
    """A calibration directory whose run.json is gone: refused (it cannot be checked), then restarted on request."""
    config, original = finished
    out = tmp_path / "cal"
    shutil.copytree(original, out)
    (out / "run.json").unlink()
    code, err = _finish(_cli("calibrate", config, "-o", out, "--jobs", "1", "--quiet", "--resume"))
    assert code == 2 and "no run.json" in err
    _one_paragraph(err)
    before = (out / "iter_000" / "posterior.json").stat().st_mtime_ns
    code, err = _finish(_cli("calibrate", config, "-o", out, "--jobs", "1", "--quiet", "--resume",
                             "--restart-if-changed"))
    assert code == 0, err
    assert (out / "run.json").is_file() and (out / "iter_000" / "posterior.json").stat().st_mtime_ns != before


@pytest.mark.engine
def test_labels_with_commas_and_quotes(tmp_path, engine):
    """Labels with a comma or a quote survive calibration.json and prediction.csv (repeated labels
    are refused by the config reader, see test_errors)."""
    first, second = 'Exp 91D, virgin "first" run', "Exp 91D, again"
    raw = yaml.safe_load(CONFIG.read_text())
    raw["t_end"] = 4.0
    raw["calibration"]["data"] = [{"file": str(EXP91D), "label": first}, {"file": str(EXP91D), "label": second}]
    raw["calibration"].update({"num_samples": 4, "max_iterations": 1})
    config = tmp_path / "labels.yaml"
    config.write_text(yaml.safe_dump(raw))
    out = tmp_path / "cal"
    code, err = _finish(_cli("calibrate", config, "-o", out, "--jobs", "1", "--quiet"))
    assert code == 0, err
    result = json.loads((out / "calibration.json").read_text())
    assert list(result["rmse"]) == [first, second]
    assert result["rmse"][first] == result["rmse"][second]  # the same curve twice
    with open(out / "prediction.csv", newline="") as handle:
        rows = list(csv.reader(line for line in handle if not line.startswith("#")))
    assert rows[0][:3] == ["dataset", "time_s", "a_over_R"]
    assert {r[0] for r in rows[1:]} == {first, second} and all(len(r) == len(rows[0]) for r in rows)


# ----------------------------------------------------------------------------- executors


def test_dask_without_scheduler_is_an_error(tmp_path):
    code, err = _finish(_cli("calibrate", small_config(tmp_path), "-o", tmp_path / "out", "--executor", "dask"),
                        timeout=60)
    assert code == 2 and "--scheduler" in err
    _one_paragraph(err)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786:1", "tcp://127.0.0.1:99999", "http//x", "tcp://", "a b"])
def test_malformed_dask_address_is_an_error(tmp_path, address):
    code, err = _finish(_cli("calibrate", small_config(tmp_path), "-o", tmp_path / "out", "--executor", "dask",
                             "--scheduler", address), timeout=60)
    assert code == 2 and "not a Dask scheduler address" in err
    _one_paragraph(err)
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def reference(tmp_path_factory, engine):
    """(config, results) of an uninterrupted reduced calibration with --jobs 2."""
    base = tmp_path_factory.mktemp("reference")
    config = small_config(base, num_samples=12, max_iterations=2, t_end=16.0)
    code, err = _finish(_cli("calibrate", config, "-o", base / "out", "--jobs", "2", "--quiet"))
    assert code == 0, err
    return config, _results(base / "out")


def _start_and_catch_engines(config: Path, out: Path, *extra) -> tuple[subprocess.Popen, dict]:
    """Start `calibrate --jobs 2`; return it and its process family once iteration 1's engines run."""
    proc = _cli("calibrate", config, "-o", out, "--jobs", "2", "--quiet", *extra)
    _wait_for(lambda: any((out / "iter_001" / "engine").glob("chunk_*/.launch.json")))
    family = _descendants(proc.pid)
    assert any("lmp" in cmd or "liggghts" in cmd.lower() for _, cmd in family.values()), family
    lock = os.path.realpath(out / ".lock")
    for pid in family:  # only the calibrate process itself holds the output directory's lock
        try:
            links = [os.readlink(fd) for fd in Path(f"/proc/{pid}/fd").iterdir()]
        except OSError:
            continue
        assert lock not in links, f"process {pid} ({family[pid][1]}) holds the lock"
    return proc, family


@pytest.mark.slow
@pytest.mark.engine
def test_sigterm_stops_workers_and_engines_and_resumes(tmp_path, reference):
    """SIGTERM to `calibrate --jobs 2` while its engines run: exit 143 at once, no process and no .tmp file
    left, the lock free, and --resume gives the uninterrupted posterior."""
    config, expected = reference
    out = tmp_path / "cal"
    proc, family = _start_and_catch_engines(config, out)
    started = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    code, err = _finish(proc, timeout=60)
    assert code == 143 and "Terminated" in err and "Traceback" not in err, err
    assert time.monotonic() - started < 20
    assert _wait_gone(family, timeout=5) == []
    assert not list(out.rglob("*.tmp"))
    assert (out / "iter_000" / "posterior.json").is_file() and not (out / "iter_001" / "posterior.json").exists()
    code, err = _finish(_cli("calibrate", config, "-o", out, "--jobs", "2", "--quiet", "--resume"))
    assert code == 0, err
    assert _results(out) == expected


@pytest.mark.slow
@pytest.mark.engine
def test_sigkill_of_the_parent_leaves_no_process_and_resumes(tmp_path, reference):
    """kill -9 of the calibrate process alone: its workers and their engines die with it, the lock is free at
    once, and --resume gives the uninterrupted posterior."""
    config, expected = reference
    out = tmp_path / "cal"
    proc, family = _start_and_catch_engines(config, out)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    assert _wait_gone(family, timeout=10) == []
    with open(out / ".lock") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)  # nobody holds it any more
    code, err = _finish(_cli("calibrate", config, "-o", out, "--jobs", "2", "--quiet", "--resume"))
    assert code == 0, err
    assert _results(out) == expected


@pytest.fixture
def dask_cluster_procs(tmp_path):
    """A real Dask scheduler and one worker on 127.0.0.1: (address, scheduler process, worker process)."""
    from .conftest import dask_processes

    with dask_processes(tmp_path, 1) as (address, scheduler, workers):
        yield address, scheduler, workers[0]


@pytest.mark.slow
@pytest.mark.engine
def test_scheduler_that_dies_mid_run(tmp_path, reference, dask_cluster_procs):
    """The Dask scheduler killed mid-calibration: one paragraph, the samples done are kept, --resume (here on
    local processes) completes it with the uninterrupted posterior."""
    address, scheduler, _ = dask_cluster_procs
    config, expected = reference
    out = tmp_path / "cal"
    proc = _cli("calibrate", config, "-o", out, "--executor", "dask", "--scheduler", address, "--quiet")
    sims = out / "iter_001" / "simulations"
    _wait_for(lambda: sims.is_dir() and any(sims.glob("sample_*.json")))
    scheduler.kill()
    code, err = _finish(proc, timeout=120)
    assert code == 6, err
    _one_paragraph(err)
    assert "Dask scheduler" in err and "Traceback" not in err and "--resume" in err
    assert not list(out.rglob("*.tmp"))
    done = {p.name: p.stat().st_mtime_ns for p in sims.glob("sample_*.json")}
    assert done
    code, err = _finish(_cli("calibrate", config, "-o", out, "--jobs", "2", "--quiet", "--resume"))
    assert code == 0, err
    assert _results(out) == expected
    assert {p: (sims / p).stat().st_mtime_ns for p in done} == done, "a completed sample was run again"


def _half_a_result(executor_id: int, seconds: float) -> int:
    """In a local worker: write the start of a result frame to the result pipe of the pool of the executor
    executor_id (the forked worker holds the parent's objects at the same ids), as a worker killed while
    sending its result leaves it, then wait to be stopped."""
    import gc
    import struct
    from multiprocessing.queues import SimpleQueue

    from sinterflow.executors import LocalExecutor

    pools = [o for o in gc.get_objects() if isinstance(o, LocalExecutor) and id(o) == executor_id]
    assert len(pools) == 1 and pools[0]._pool is not None
    writer = pools[0]._pool._result_queue._writer
    assert isinstance(pools[0]._pool._result_queue, SimpleQueue)
    os.write(writer.fileno(), struct.pack("!i", 1000) + b"x" * 10)  # a frame header for 1000 bytes, then 10
    time.sleep(seconds)
    return 0


def test_terminate_after_a_worker_died_mid_result_leaves_no_thread_waiting():
    """A worker stopped while it wrote its result leaves a partial frame in the result pipe; the pool's manager
    thread then waits for the rest, and the interpreter's exit (which joins that thread) would hang for ever
    after a SIGTERM. terminate() ends that wait."""
    from sinterflow.executors import LocalExecutor

    executor = LocalExecutor(2)
    executor.start()
    pool = executor._pool
    future = pool.submit(_half_a_result, id(executor), 30.0)
    time.sleep(1.0)  # the frame is written and the manager thread waits in recv for its rest
    manager = pool._executor_manager_thread
    assert manager.is_alive() and not future.done()
    executor.terminate()
    manager.join(timeout=10)
    assert not manager.is_alive(), "the pool's manager thread still waits for the rest of a result"


@pytest.mark.parametrize("watch", ["setpriv", "preexec_fn"])
def test_the_launch_watch_kills_a_child_of_a_dead_parent(tmp_path, watch):
    """The launch's watch (setpriv and the shell where they exist, else a preexec_fn) gives the launched program
    SIGKILL when its launching process dies by kill -9, keeps its process id (the launch record's), and starts
    nothing when the launching process is not its parent any more."""
    from sinterflow.engine import run

    script = tmp_path / "launch.py"
    script.write_text(
        "import os, subprocess, sys, time\n"
        "from sinterflow.engine import run\n"
        f"if {watch == 'preexec_fn'!r}:\n"
        "    run._watch_tools = None\n"
        "command, preexec = run._die_with_parent(['sleep', '60'], os.getpid())\n"
        "proc = subprocess.Popen(command, preexec_fn=preexec, start_new_session=True)\n"
        "print(proc.pid, flush=True)\n"
        "time.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    pid = int(parent.stdout.readline())
    _wait_for(lambda: Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].endswith(b"sleep"), timeout=10)
    ticks = process_start_ticks(pid)
    parent.kill()
    parent.wait()
    assert _wait_gone({pid: (ticks, "sleep")}, timeout=5) == []
    if watch == "setpriv":
        if not run._watch_tools:
            run._die_with_parent(["true"], os.getpid())   # finds the tools
        assert run._watch_tools, "setpriv (util-linux) and /bin/sh are part of every Debian system"
        stranger = os.getpid() + 1 if os.getpid() + 1 != os.getppid() else os.getpid() + 2
        command, preexec = run._die_with_parent(["sh", "-c", f"touch {tmp_path / 'ran'}"], stranger)
        assert preexec is None and subprocess.run(command).returncode == 1
        assert not (tmp_path / "ran").exists()
        command, _ = run._die_with_parent(["sh", "-c", f"touch {tmp_path / 'ran'}"], os.getpid())
        assert subprocess.run(command).returncode == 0 and (tmp_path / "ran").exists()
