"""The MPI engine: build variant and cache key, launch on N ranks, clear errors, and MPI = serial on a block."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from sinterflow import block as blocks
from sinterflow.config import load_config
from sinterflow.engine import build
from sinterflow.engine.profile import Engine, find_engine
from sinterflow.engine.run import MPIRUN_FLAGS, launch_command, run_deck
from sinterflow.errors import BuildError, EngineError
from sinterflow.paths import CONFIGS_DIR
from sinterflow.physics.parameters import time_grid

T_END = 1.0            # s: through the 2 -> 3 regime switch of PA12 (t_vis ~ 0.6 s)
OUTPUT_INTERVAL = 0.05  # s


@pytest.fixture(scope="session")
def mpi_engine():
    """The cached MPI engine; fails (not skips) when `sinterflow engine build --mpi` has not been run."""
    return find_engine(mpi=True)


@pytest.fixture(scope="module")
def pa12():
    """The spec's PA12 (virgin, Exp91D) pair parameters in the consistent formulation."""
    params = load_config(CONFIGS_DIR / "pa12_virgin.yaml").pair(formulation="consistent")
    assert params.formulation == "consistent"
    return params


def block_run(engine: Engine, run_dir: Path, params, *, n: int = 4, ranks: int = 1, processors: str = "1 1 1",
              t_end: float = T_END, timeout_s: float = 300.0):
    """Run an n^3 block on `ranks` ranks; return (block, steps, contacts, atom positions, log text)."""
    block = blocks.Block(n, params)
    dt, per_output, outputs = time_grid(params, t_end, OUTPUT_INTERVAL)
    deck = blocks.render(block, dt=dt, steps_per_output=per_output, outputs=outputs, processors=processors)
    blocks.run_block(engine, run_dir, block, deck, ranks=ranks, timeout_s=timeout_s)
    steps, contacts = blocks.read_contacts(run_dir / blocks.DUMP_NAME)
    _, positions = blocks.read_atoms(run_dir / blocks.ATOMS_NAME)
    return block, steps, contacts, positions, (run_dir / "log.liggghts").read_text()


# ----------------------------------------------------------------------------- MPI = serial


@pytest.mark.engine
def test_block_on_two_ranks_equals_one_rank(mpi_engine, engine, pa12, tmp_path):
    assert mpi_engine.mpi and not engine.mpi
    block, steps1, one, pos1, log1 = block_run(mpi_engine, tmp_path / "np1", pa12)
    _, steps2, two, pos2, log2 = block_run(mpi_engine, tmp_path / "np2", pa12, ranks=2, processors="2 1 1")
    _, steps_s, serial, _, _ = block_run(engine, tmp_path / "serial", pa12)
    assert "1 by 1 by 1 MPI processor grid" in log1 and "on 1 procs" in log1
    assert "2 by 1 by 1 MPI processor grid" in log2 and "on 2 procs" in log2
    assert np.array_equal(steps1, steps2) and len(steps1) == round(T_END / OUTPUT_INTERVAL) + 1

    # every nearest-neighbour contact and nothing else (no second neighbours before a/R ~ 0.77)
    expected = block.nearest_neighbour_pairs()
    assert len(expected) == 3 * 4 * 4 * 3
    assert set(one) == set(two) == set(serial) == expected

    # some contacts cross the sub-domain boundary: LIGGGHTS splits the box in x at its middle
    lo, hi = block.box()
    split = 0.5 * (lo + hi)
    x = pos2[0, :, 0]
    crossing = [(i, j) for i, j in expected if (x[i - 1] - split) * (x[j - 1] - split) < 0]
    assert len(crossing) == 16, "the 4 x 4 contacts between the two middle layers cross the split"
    assert np.all(np.abs(pos2 - pos1) < 1e-8 * pa12.radius)

    radius = pa12.radius
    worst = {}
    for name, other in (("2 ranks", two), ("serial binary", serial)):
        diffs = []
        for key in expected:
            a1 = np.sqrt(one[key]["overlap"] / radius)
            a2 = np.sqrt(other[key]["overlap"] / radius)
            assert np.all(np.isfinite(a1)) and np.all(np.isfinite(a2)), key
            assert np.array_equal(one[key]["regime"], other[key]["regime"]), (name, key)
            diffs.append(np.max(np.abs(a1 - a2)))
        worst[name] = max(diffs)
        assert worst[name] <= 1e-8, (name, worst[name])
    assert max(np.max(np.abs(np.sqrt(one[k]["overlap"] / radius) - np.sqrt(two[k]["overlap"] / radius)))
               for k in crossing) <= 1e-8
    # the check covers all three regimes and real neck growth
    final = np.array([np.sqrt(one[k]["overlap"][-1] / radius) for k in expected])
    assert {int(one[k]["regime"][-1]) for k in expected} == {3}
    assert {int(one[k]["regime"][1]) for k in expected} <= {1, 2}
    assert np.all((final > 0.3) & (final < 0.77)), (final.min(), final.max())


# ----------------------------------------------------------------------------- launch and its errors


def test_mpi_launch_command(tmp_path):
    fake = Engine(str(tmp_path / "lmp"), "0" * 16, "3.8.0", ("sintering",), "test", mpi=True)
    command, env = launch_command(fake, "in.block", 2)
    assert Path(command[0]).name == "mpirun"
    assert command[1:3] == ["-np", "2"]
    assert all(flag in command for flag in MPIRUN_FLAGS)
    assert "--bind-to" in command and command[command.index("--bind-to") + 1] == "none"
    assert command[command.index(fake.path):] == [fake.path, "-in", "in.block", "-log", "log.liggghts",
                                                  "-echo", "none"]
    if os.geteuid() == 0:
        assert env["OMPI_ALLOW_RUN_AS_ROOT"] == env["OMPI_ALLOW_RUN_AS_ROOT_CONFIRM"] == "1"
    serial = Engine(str(tmp_path / "lmp"), "0" * 16, "3.8.0", ("sintering",), "test")
    assert launch_command(serial, "in.block", 1) == ([serial.path, "-in", "in.block", "-log", "log.liggghts",
                                                      "-echo", "none"], None)


@pytest.mark.parametrize("ranks", [0, -1, 1.5, True])
def test_bad_rank_counts(tmp_path, ranks):
    fake = Engine(str(tmp_path / "lmp"), "0" * 16, "3.8.0", ("sintering",), "test", mpi=True)
    with pytest.raises(EngineError, match="whole number >= 1"):
        run_deck(fake, tmp_path, "in.block", timeout_s=10, ranks=ranks)
    assert list(tmp_path.iterdir()) == []


def test_ranks_with_the_serial_binary_is_refused_before_launch(fake_engine, tmp_path):
    marker = tmp_path / "launched"
    serial = Engine(str(fake_engine(f"touch {marker}")), "0" * 16, "3.8.0", ("sintering",), "test")
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    with pytest.raises(EngineError, match=r"2 MPI ranks.*serial binary.*engine build --mpi"):
        run_deck(serial, run_dir, "in.block", timeout_s=10, ranks=2)
    assert not marker.exists() and list(run_dir.iterdir()) == [], "nothing may be launched or written"


@pytest.mark.engine
def test_serial_binary_as_mpi_engine_is_refused(engine, monkeypatch):
    monkeypatch.setenv("SINTERFLOW_LIGGGHTS_MPI", engine.path)
    with pytest.raises(EngineError, match=r"SINTERFLOW_LIGGGHTS_MPI.*serial binary.*engine build --mpi"):
        find_engine(mpi=True)
    with pytest.raises(EngineError, match=r"--engine.*serial binary"):
        find_engine(engine.path, mpi=True)


@pytest.mark.engine
def test_mpi_engine_overrides(mpi_engine, monkeypatch, run_cli):
    monkeypatch.setenv("SINTERFLOW_LIGGGHTS_MPI", mpi_engine.path)
    by_env = find_engine(mpi=True)
    assert by_env.origin == "SINTERFLOW_LIGGGHTS_MPI" and by_env.mpi and by_env.path == mpi_engine.path
    assert find_engine(mpi_engine.path, mpi=True).origin == "--engine"
    monkeypatch.delenv("SINTERFLOW_LIGGGHTS_MPI")
    info = json.loads(run_cli("engine", "info", "--json", env={k: v for k, v in os.environ.items()
                                                               if not k.startswith("SINTERFLOW_LIGGGHTS")}).stdout)
    assert info["mpi"] is False and info["origin"] == "cache"
    assert info["mpi_engine"]["path"] == mpi_engine.path and info["mpi_engine"]["mpi"] is True
    assert info["mpi_engine"]["hash"] != info["hash"] and info["mpi_engine"]["origin"] == "cache"
    manifest = json.loads((Path(mpi_engine.path).parent / "engine.json").read_text())
    assert manifest["mpi"] is True and manifest["mpi_implementation"].startswith("Open MPI ")
    assert manifest["hash"] == build.cache_key(manifest["source_sha256"], build.variant(mpi=True).flags)


@pytest.mark.engine
def test_timeout_kills_every_rank(mpi_engine, pa12, tmp_path):
    block = blocks.Block(6, pa12)
    dt, per_output, _ = time_grid(pa12, T_END, OUTPUT_INTERVAL)
    deck = blocks.render(block, dt=dt, steps_per_output=per_output, outputs=100_000, processors="2 1 1")
    run_dir = tmp_path / "hang"
    started = time.monotonic()
    with pytest.raises(EngineError, match="did not finish within 3 s"):
        blocks.run_block(mpi_engine, run_dir, block, deck, ranks=2, timeout_s=3)
    assert time.monotonic() - started < 30
    time.sleep(0.5)
    left = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and Path(os.readlink(proc / "cwd")) == run_dir.resolve():
                left.append((proc.name, (proc / "cmdline").read_bytes()))
        except OSError:
            continue
    assert left == [], f"processes of the killed run are still alive: {left}"


@pytest.mark.engine
def test_rank_count_that_the_processor_grid_refuses(mpi_engine, pa12, tmp_path):
    block = blocks.Block(2, pa12)
    dt, per_output, outputs = time_grid(pa12, 0.1, OUTPUT_INTERVAL)
    deck = blocks.render(block, dt=dt, steps_per_output=per_output, outputs=outputs, processors="2 1 1")
    # checked before launch by the block runner: nothing written
    with pytest.raises(EngineError, match=r"processors 2 1 1.*needs 2 MPI ranks, not 3.*Fix:"):
        blocks.run_block(mpi_engine, tmp_path / "three", block, deck, ranks=3)
    assert not (tmp_path / "three").exists()
    # and LIGGGHTS' own refusal, for any deck, made into one paragraph
    run_dir = tmp_path / "engine-says-no"
    run_dir.mkdir()
    (run_dir / blocks.DATA_NAME).write_text(blocks.data_file(block))
    (run_dir / blocks.DECK_NAME).write_text(deck)
    with pytest.raises(EngineError) as caught:
        run_deck(mpi_engine, run_dir, blocks.DECK_NAME, timeout_s=60, ranks=3)
    text = str(caught.value)
    assert "`processors 2 1 1`" in text and "3 rank(s)" in text and "Specified processors" in text
    assert "Fix:" in text and "\n" not in text, "one paragraph"
    assert not (run_dir / blocks.DUMP_NAME).exists() or "ITEM" not in (run_dir / blocks.DUMP_NAME).read_text()


# ----------------------------------------------------------------------------- the build variant


def test_mpi_variant_and_its_cache_key(monkeypatch):
    serial = build.variant(mpi=False)
    assert serial is build.SERIAL and serial.flags == build.BUILD_FLAGS and not serial.mpi
    monkeypatch.setattr(build, "mpi_identity", lambda: "Open MPI 4.1.4")
    mpi = build.variant(mpi=True)
    assert mpi.mpi and mpi.make_target == "mpi" and mpi.binary_name != serial.binary_name
    assert mpi.current_file != serial.current_file
    assert "Open MPI 4.1.4" in mpi.flags and "VTK_LIB=" in mpi.flags and "{jobs}" in mpi.flags
    key = build.cache_key("a" * 64, mpi.flags)
    assert key != build.cache_key("a" * 64, serial.flags)
    monkeypatch.setattr(build, "mpi_identity", lambda: "Open MPI 5.0.0")
    assert build.cache_key("a" * 64, build.variant(mpi=True).flags) != key, "the MPI version is in the key"


def test_mpi_build_without_openmpi_says_what_to_install(run_cli, clean_env, tmp_path):
    home = Path(clean_env["SINTERFLOW_HOME"])
    env = {**os.environ, "PATH": str(tmp_path / "empty-bin")}
    result = run_cli("engine", "build", "--mpi", env=env, timeout=60)
    assert result.returncode == BuildError.exit_code, result.stderr
    assert "Traceback" not in result.stderr
    assert "mpicxx and mpirun are not installed" in result.stderr
    assert "apt-get install libopenmpi-dev openmpi-bin" in result.stderr and "Fix:" in result.stderr
    assert not home.exists() or list(home.iterdir()) == [], "nothing may be written before the check"


@pytest.mark.engine
def test_particle_config_on_two_ranks_equals_one(mpi_engine, engine, run_cli, tmp_path):
    """`sinterflow simulate CONFIG --ranks 2` on the shipped block config (the shared many-particle path) gives
    the per-contact curves of the serial run within 1e-8 in a/R; --ranks on a pair config is refused."""
    import csv

    tables = {}
    for ranks in (1, 2):
        out = tmp_path / f"r{ranks}"
        result = run_cli("simulate", CONFIGS_DIR / "pa12_block.yaml", "--output", out, "--t-end", "0.5",
                         "--ranks", ranks, timeout=300)
        assert result.returncode == 0, result.stderr
        with open(out / "contacts.csv", newline="") as handle:
            rows = list(csv.reader(line for line in handle if not line.startswith("#")))
        header, body = rows[0], rows[1:]
        key = [header.index("time_s"), header.index("id1"), header.index("id2")]
        value = header.index("a_over_R")
        tables[ranks] = {tuple(float(r[k]) for k in key): float(r[value]) for r in body}
        assert json.loads((out / "summary.json").read_text())["engine"]["mpi"] is (ranks > 1)
    assert tables[1].keys() == tables[2].keys() and len(tables[1]) > 100
    assert max(abs(tables[1][k] - tables[2][k]) for k in tables[1]) <= 1e-8
    refused = run_cli("simulate", CONFIGS_DIR / "pa12_virgin.yaml", "--output", tmp_path / "pair", "--ranks", 2)
    assert refused.returncode == 2 and "--ranks" in refused.stderr and "Traceback" not in refused.stderr
