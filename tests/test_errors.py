"""Bad input gets a clear one-paragraph error from the real `sinterflow` command, never a traceback.

Every case runs the installed console script in a subprocess and checks the exit code, the absence
of a traceback, and that the message names the file, the line and the field where that applies,
and says how to fix it.
"""

from __future__ import annotations

import os
import re
import sys
import time
from pathlib import Path

import pytest

from sinterflow.paths import CONFIGS_DIR

# A small valid config without calibration; line numbers below refer to this text.
BASE = """\
material: PA12
state: virgin
radius: 32.1e-6
formulation: consistent
parameters:
  consistent:
    separation_distance: 6.5e-7
    fluidity: 2.7e-5
t_end: 1.0
output_interval: 0.16666666666666666
"""
VALID_CURVE = "# particle_radius_R_m: 3.21e-5\ntime_s,a_over_R\n0,0.0\n1,0.3\n2,0.4\n"
VIRGIN = (CONFIGS_DIR / "pa12_virgin.yaml").read_text()
DATA_LINE = next(i for i, ln in enumerate(VIRGIN.splitlines(), 1) if ln.strip().startswith("- file:"))


def line_of(text: str, fragment: str) -> int:
    """1-based number of the only line containing fragment."""
    hits = [i for i, ln in enumerate(text.splitlines(), 1) if fragment in ln]
    assert len(hits) == 1, (fragment, hits)
    return hits[0]


def write(tmp_path: Path, text: str, name: str = "config.yaml") -> Path:
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def calibration_config(tmp_path: Path, data_file: str = "data/curve.csv", *, replace: tuple[str, str] | None = None,
                       curve: str | None = VALID_CURVE) -> Path:
    """configs/pa12_virgin.yaml copied into tmp_path with its data entry pointing at data_file (relative)."""
    text = re.sub(r"(- file: )\S+", lambda m: m.group(1) + data_file, VIRGIN, count=1)
    if replace is not None:
        assert text.count(replace[0]) == 1, replace[0]
        text = text.replace(replace[0], replace[1])
    if curve is not None:
        write(tmp_path, curve, data_file)
    return write(tmp_path, text, "pa12.yaml")


def assert_clear_error(result, *needles: str, path: Path | str | None = None, line: int | None = None,
                       field: str | None = None, one_line: bool = True, fix: bool = True) -> str:
    """A non-zero exit, no traceback, 'Error:' naming path/line/field, the needles and 'Fix:'."""
    err = result.stderr
    assert result.returncode != 0, (result.returncode, result.stdout, err)
    assert "Traceback" not in err and "Traceback" not in result.stdout, err
    assert err.startswith("Error: "), err
    if one_line:
        assert len(err.strip().splitlines()) == 1, err
    if path is not None:
        assert str(path) in err, err
    if line is not None:
        assert f"line {line}," in err or f"line {line}:" in err, err
    if field is not None:
        assert f"field '{field}'" in err, err
    if fix:
        assert "Fix: " in err, err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def simulate(run_cli, config: Path, tmp_path: Path, *args, **kwargs):
    return run_cli("simulate", config, "--output", tmp_path / "out", *args, **kwargs)


# ----------------------------------------------------------------------------- config files


def test_unknown_top_level_key_names_file_line_and_field(run_cli, tmp_path):
    text = BASE.replace("t_end: 1.0", "t_endd: 1.0")
    config = write(tmp_path, text)
    result = simulate(run_cli, config, tmp_path)
    err = assert_clear_error(result, "unknown key", "t_end", path=config, line=line_of(text, "t_endd"),
                             field="t_endd")
    assert result.returncode == 2
    assert not (tmp_path / "out").exists(), "a rejected config must not start a run"
    assert "line 9" in err  # the literal line of t_endd in BASE


def test_unknown_nested_key_names_the_nested_line(run_cli, tmp_path):
    text = BASE.replace("    fluidity: 2.7e-5", "    fluiditty: 2.7e-5")
    config = write(tmp_path, text)
    line = line_of(text, "fluiditty")
    assert line == 8
    assert_clear_error(simulate(run_cli, config, tmp_path), "unknown key", "fluidity, separation_distance",
                       path=config, line=line, field="parameters.consistent.fluiditty")


def test_unknown_key_deep_in_calibration(run_cli, tmp_path):
    config = calibration_config(tmp_path, replace=("  seed: 1", "  seed: 1\n  sead: 2"))
    line = line_of(config.read_text(), "sead")
    assert_clear_error(simulate(run_cli, config, tmp_path), "unknown key", path=config, line=line,
                       field="calibration.sead")


@pytest.mark.parametrize("value", ["0", "0.0", "-1.0e-5", "-1e-5"])
def test_zero_or_negative_radius_in_config(run_cli, tmp_path, value):
    text = BASE.replace("radius: 32.1e-6", f"radius: {value}")
    config = write(tmp_path, text)
    assert_clear_error(simulate(run_cli, config, tmp_path), "must be positive", path=config, line=3,
                       field="radius")


@pytest.mark.parametrize("value", ["0", "-3.2e-5", "-1"])
def test_zero_or_negative_radius_option(run_cli, tmp_path, value):
    config = write(tmp_path, BASE)
    err = assert_clear_error(simulate(run_cli, config, tmp_path, f"--radius={value}"), "must be positive",
                             field="--radius")
    assert "--radius > 0" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("option", ["--fluidity", "--separation-distance", "--t-end", "--timeout"])
def test_non_positive_numeric_options(run_cli, tmp_path, option):
    config = write(tmp_path, BASE)
    assert_clear_error(simulate(run_cli, config, tmp_path, f"{option}=0"), "must be positive", field=option)


def test_exponent_without_dot_is_a_number(run_cli, tmp_path):
    """YAML 1.1 reads 3.21e-5 as a number but 3e-5 as text; a radius written 3e-5 must be accepted."""
    from sinterflow.config import load_config

    config = write(tmp_path, BASE.replace("radius: 32.1e-6", "radius: 3e-5").replace("fluidity: 2.7e-5",
                                                                                       "fluidity: 27E-6"))
    cfg = load_config(config)
    assert cfg.radius == 3e-5
    assert cfg.fluidity == 27e-6


@pytest.mark.parametrize("original,bad,field", [
    ("radius: 32.1e-6", 'radius: "abc"', "radius"),
    ("radius: 32.1e-6", "radius: 32.1 um", "radius"),
    ("    fluidity: 2.7e-5", "    fluidity: 2.7e-5 1/(Pa s)", "parameters.consistent.fluidity"),
    ("    fluidity: 2.7e-5", '    fluidity: "1e-5 m"', "parameters.consistent.fluidity"),
    ("t_end: 1.0", "t_end: [1, 2]", "t_end"),
])
def test_non_numeric_value(run_cli, tmp_path, original, bad, field):
    text = BASE.replace(original, bad)
    config = write(tmp_path, text)
    err = assert_clear_error(simulate(run_cli, config, tmp_path), "must be a number", "no unit suffix", path=config,
                             line=line_of(text, bad.strip()), field=field)
    shown = bad.split(": ", 1)[1].strip('"')
    assert f"got {shown!r}" in err or f"got {shown}" in err.replace("'", ""), err  # the value as written


def test_missing_config_file(run_cli, tmp_path):
    missing = tmp_path / "nowhere" / "missing.yaml"
    assert_clear_error(simulate(run_cli, missing, tmp_path), "does not exist", "configs/", path=missing)


def test_invalid_yaml_names_the_line(run_cli, tmp_path):
    text = BASE.replace("state: virgin", "state: [virgin")
    config = write(tmp_path, text)
    assert_clear_error(simulate(run_cli, config, tmp_path), "not valid YAML", path=config)


def test_unknown_material(run_cli, tmp_path):
    text = BASE.replace("material: PA12", "material: PA13")
    config = write(tmp_path, text)
    assert_clear_error(simulate(run_cli, config, tmp_path), "unknown material 'PA13'", "PA12", "PS",
                       "data/materials.yaml", path=config, line=1, field="material")


# ----------------------------------------------------------------------------- calibration block and data


def test_shipped_config_copied_elsewhere_misses_its_data_file(run_cli, tmp_path):
    """configs/pa12_virgin.yaml copied to tmp_path: its relative data path no longer resolves."""
    config = write(tmp_path, VIRGIN, "copied.yaml")
    relative = re.search(r"- file: (\S+)", VIRGIN).group(1)
    resolved = (tmp_path / relative).resolve()
    err = assert_clear_error(simulate(run_cli, config, tmp_path), "does not exist", "relative to the config",
                             path=config, line=DATA_LINE, field="calibration.data[0].file")
    assert str(resolved) in err


def test_wrong_relative_data_path(run_cli, tmp_path):
    config = calibration_config(tmp_path, "../measured/typo.csv", curve=None)
    err = assert_clear_error(simulate(run_cli, config, tmp_path), "does not exist", path=config, line=DATA_LINE,
                             field="calibration.data[0].file")
    assert str((tmp_path / "../measured/typo.csv").resolve()) in err


def test_valid_calibration_block_is_accepted(tmp_path):
    """The control for the data-file cases: the same copy with a valid CSV loads."""
    from sinterflow.config import load_config

    cfg = load_config(calibration_config(tmp_path))
    assert cfg.calibration.data[0].time_s == (0.0, 1.0, 2.0)
    assert cfg.calibration.num_samples == 50


@pytest.mark.parametrize("name,curve,needles,line", [
    ("empty", "# particle_radius_R_m: 3.21e-5\ntime_s,a_over_R\n", ("no data rows",), None),
    ("nonmonotonic", "time_s,a_over_R\n0,0.1\n1,0.2\n0.5,0.3\n", ("does not increase", "0.5"), 4),
    ("duplicate", "time_s,a_over_R\n0,0.1\n1,0.2\n1,0.3\n", ("does not increase",), 4),
    ("negative", "time_s,a_over_R\n0,0.1\n1,-0.2\n", ("negative", "-0.2"), 3),
    ("text", "time_s,a_over_R\n0,0.1\n1,abc\n", ("not two numbers",), 3),
    ("nan", "time_s,a_over_R\n0,0.1\n1,nan\n", ("non-finite",), 3),
    ("no_header", "0,0.1\n1,0.2\n", ("column header",), 1),
])
def test_bad_data_file(run_cli, tmp_path, name, curve, needles, line):
    config = calibration_config(tmp_path, f"data/{name}.csv", curve=curve)
    data = tmp_path / "data" / f"{name}.csv"
    assert_clear_error(simulate(run_cli, config, tmp_path), *needles, path=data, line=line)


def test_inverted_box(run_cli, tmp_path):
    bad = "fluidity: {param_min: 1.0e-3, param_max: 1.0e-7, log_scale: true}"
    config = calibration_config(tmp_path, replace=("fluidity: {param_min: 1.0e-7, param_max: 1.0e-3, log_scale: true}",
                                                   bad))
    assert_clear_error(simulate(run_cli, config, tmp_path), "inverted", "param_min", path=config,
                       line=line_of(config.read_text(), bad),
                       field="calibration.parameters.consistent.fluidity.param_max")


def test_num_samples_one(run_cli, tmp_path):
    config = calibration_config(tmp_path, replace=("num_samples: 50", "num_samples: 1"))
    assert_clear_error(simulate(run_cli, config, tmp_path), "at least 2", path=config,
                       line=line_of(config.read_text(), "num_samples"), field="calibration.num_samples")


def test_unknown_calibrated_parameter(run_cli, tmp_path):
    bad = "viscosity: {param_min: 1.0e-7, param_max: 1.0e-3, log_scale: true}"
    config = calibration_config(tmp_path, replace=("fluidity: {param_min: 1.0e-7, param_max: 1.0e-3, log_scale: true}",
                                                   bad))
    assert_clear_error(simulate(run_cli, config, tmp_path), "unknown key", "fluidity, separation_distance",
                       path=config, line=line_of(config.read_text(), "viscosity"),
                       field="calibration.parameters.consistent.viscosity")


def test_bad_batch_table(run_cli, tmp_path):
    config = write(tmp_path, BASE)
    table = write(tmp_path, "fluidity,separation_distance\n2.7e-5,6.5e-7\n2.7e-5,-1\n", "table.csv")
    assert_clear_error(run_cli("batch", config, table, "--output", tmp_path / "out"), "must be positive",
                       path=table, line=3, field="separation_distance")
    table.write_text("fluidity,viscosity\n2.7e-5,1\n")
    assert_clear_error(run_cli("batch", config, table, "--output", tmp_path / "out"), "unknown column",
                       path=table, line=1, field="viscosity")


# ----------------------------------------------------------------------------- the engine


def test_missing_engine_says_to_build_it(run_cli, tmp_path, clean_env):
    home = Path(os.environ["SINTERFLOW_HOME"])
    err = assert_clear_error(run_cli("simulate", CONFIGS_DIR / "pa12_virgin.yaml", "--output", tmp_path / "out"),
                             "`sinterflow engine build`", str(home))
    assert "SINTERFLOW_LIGGGHTS" in err
    assert_clear_error(run_cli("engine", "info", "--json"), "`sinterflow engine build`")


def test_engine_variable_pointing_nowhere(run_cli, tmp_path):
    missing = tmp_path / "no" / "lmp_serial"
    env = {**os.environ, "SINTERFLOW_LIGGGHTS": str(missing)}
    err = assert_clear_error(run_cli("simulate", CONFIGS_DIR / "pa12_virgin.yaml", "--output", tmp_path / "out",
                                     env=env), "SINTERFLOW_LIGGGHTS", "not an executable", str(missing))
    assert "sinterflow engine build" in err
    assert_clear_error(run_cli("engine", "info", "--json", env=env), "SINTERFLOW_LIGGGHTS", str(missing))
    # --engine is named as the origin when it is the option that is wrong
    assert_clear_error(run_cli("engine", "info", "--engine", missing), "--engine", str(missing))


def config_for_fake(tmp_path: Path) -> Path:
    return write(tmp_path, BASE, "fake.yaml")


def test_engine_crash_keeps_the_run_directory(run_cli, fake_engine, tmp_path):
    fake = fake_engine('echo "Setting up run"\necho "ERROR: something broke (fake.cpp:42)"\nexit 1')
    out = tmp_path / "crash_out"
    env = {**os.environ, "SINTERFLOW_LIGGGHTS": str(fake)}
    result = run_cli("simulate", config_for_fake(tmp_path), "--output", out, env=env)
    err = assert_clear_error(result, "exited with code 1", "ERROR: something broke (fake.cpp:42)",
                             f"The run directory is kept: {out}", one_line=False)
    assert result.returncode == 3
    assert (out / "in.pairs").is_file()
    assert "pair_style      gran model sintering" in (out / "in.pairs").read_text()
    assert "ERROR: something broke" in (out / "engine.out").read_text()
    assert err.index("ERROR: something broke") < err.index("Fix:")


def _alive(pid: int) -> bool:
    """Whether pid is a running process (a zombie waiting for its reaper counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_engine_hang_is_killed_after_timeout(run_cli, fake_engine, tmp_path):
    shell_pid, sleep_pid = tmp_path / "shell.pid", tmp_path / "sleep.pid"
    fake = fake_engine(f'echo $$ > "{shell_pid}"\nsleep 30 &\necho $! > "{sleep_pid}"\nwait')
    out = tmp_path / "hang_out"
    started = time.monotonic()
    result = run_cli("simulate", config_for_fake(tmp_path), "--output", out, "--engine", fake, "--timeout", "1",
                     timeout=25)
    elapsed = time.monotonic() - started
    assert_clear_error(result, "hung", "within 1 s", f"The run directory is kept: {out}", "timeout")
    assert elapsed < 10, elapsed
    assert (out / "in.pairs").is_file()
    pids = [int(shell_pid.read_text()), int(sleep_pid.read_text())]
    deadline = time.monotonic() + 5
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    for pid in pids:
        assert not _alive(pid), f"engine process {pid} survived the time-out"


# A python fake engine: reads the deck like LIGGGHTS would and writes a syntactically valid local dump
# with one block per output, its columns read from the deck's dump command (sinterflow.engine.dump.CONTACT_COLUMNS);
# VALUE is the four value columns of the block at BAD_BLOCK.
FAKE_DUMP = r'''
import re, sys
args = sys.argv[1:]
deck = open(args[args.index("-in") + 1]).read()
match = re.search(r"^dump\s+curve\s+all\s+local\s+(\d+)\s+(\S+)\s+(.+)$", deck, re.M)
every, dump_file, columns = int(match.group(1)), match.group(2), match.group(3).strip()
steps = int(re.search(r"^run\s+(\d+)", deck, re.M).group(1))
open(args[args.index("-log") + 1], "w").write("LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, fake)\n")
with open(dump_file, "w") as out:
    for k, step in enumerate(range(0, steps + 1, every)):
        values = "VALUE" if k == BAD_BLOCK else f"{k * 1e-7:.17g} 2 4e-12 {k * 1e-7 + 1e-9:.17g}"
        out.write(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ENTRIES\n1\nITEM: BOX BOUNDS ff ff ff\n"
                  f"-1 1\n-1 1\n-1 1\nITEM: ENTRIES {columns}\n1 2 {values}\n")
'''


def dump_fake(fake_engine, tmp_path: Path, value: str, bad_block: int) -> Path:
    script = tmp_path / "fake_dump.py"
    script.write_text(FAKE_DUMP.replace("VALUE", value).replace("BAD_BLOCK", str(bad_block)))
    return fake_engine(f'exec "{sys.executable}" "{script}" "$@"')


def test_fake_dump_engine_is_a_valid_engine(run_cli, fake_engine, tmp_path):
    """Control for the NaN case: the same fake without NaN gives a normal result."""
    fake = dump_fake(fake_engine, tmp_path, "3e-7 2 4e-12 3.01e-7", 3)
    out = tmp_path / "ok_out"
    result = run_cli("simulate", config_for_fake(tmp_path), "--output", out, "--engine", fake)
    assert result.returncode == 0, result.stderr
    rows = [ln for ln in (out / "curve.csv").read_text().splitlines() if ln[:1].isdigit()]
    assert len(rows) == 7


@pytest.mark.parametrize("value,bad_block", [("nan nan nan nan", 3), ("1e-7 2 inf 1e-7", 6), ("nan 1 0 1e-9", 0)])
def test_engine_writing_nan(run_cli, fake_engine, tmp_path, value, bad_block):
    fake = dump_fake(fake_engine, tmp_path, value, bad_block)
    out = tmp_path / "nan_out"
    env = {**os.environ, "SINTERFLOW_LIGGGHTS": str(fake)}
    result = run_cli("simulate", config_for_fake(tmp_path), "--output", out, env=env)
    assert_clear_error(result, "non-finite", f"The run directory is kept: {out}")
    assert (out / "contacts.dump").is_file() and (out / "in.pairs").is_file()
    assert not (out / "summary.json").exists(), "no summary may be written from non-finite output"


def test_engine_writing_a_short_dump(run_cli, fake_engine, tmp_path):
    fake = fake_engine('printf "ITEM: TIMESTEP\\n0\\n" > contacts.dump\necho "LIGGGHTS" > log.liggghts')
    out = tmp_path / "short_out"
    assert_clear_error(run_cli("simulate", config_for_fake(tmp_path), "--output", out, "--engine", fake),
                       "contacts.dump", "truncated", f"The run directory is kept: {out}")


@pytest.mark.engine
def test_real_engine_error_unknown_command(engine, tmp_path):
    from sinterflow.engine.run import run_deck
    from sinterflow.errors import EngineError

    (tmp_path / "in.bad").write_text("units si\natom_style sphere\nfrobnicate_the_pair 1 2\n")
    with pytest.raises(EngineError) as info:
        run_deck(engine, tmp_path, "in.bad", timeout_s=30)
    text = str(info.value)
    assert "ERROR: Unknown command: frobnicate_the_pair" in text
    assert f"The run directory is kept: {tmp_path}" in text
    assert "Fix:" in text
    assert info.value.run_dir == tmp_path
    assert (tmp_path / "log.liggghts").is_file()


@pytest.mark.engine
def test_real_engine_rejects_a_rendered_deck_with_an_invalid_property(engine, tmp_path):
    from sinterflow.config import load_config
    from sinterflow.engine.run import run_deck
    from sinterflow.errors import EngineError
    from sinterflow.physics.parameters import time_grid
    from sinterflow.simulate import render_deck

    params = load_config(CONFIGS_DIR / "reference_pair.yaml").pair()
    dt, per_output, outputs = time_grid(params, 1.0, 1 / 6)
    deck = render_deck([params], dt=dt, steps_per_output=per_output, outputs=outputs)
    marker = "sinterFluidity peratomtypepair 1 "
    assert deck.count(marker) == 1
    (tmp_path / "in.pairs").write_text(deck.replace(marker, marker + "-"))
    with pytest.raises(EngineError) as info:
        run_deck(engine, tmp_path, "in.pairs", timeout_s=60)
    text = str(info.value)
    assert "exited with code 1" in text
    assert "ERROR: sinterFluidity requires values between" in text
    assert str(tmp_path) in text


def test_batch_engine_crash_names_its_run_directory(run_cli, fake_engine, tmp_path):
    fake = fake_engine('echo "ERROR: batch went wrong"\nexit 7')
    table = write(tmp_path, "fluidity,separation_distance\n2.7e-5,6.5e-7\n1e-5,3e-7\n", "table.csv")
    out = tmp_path / "batch_out"
    env = {**os.environ, "SINTERFLOW_LIGGGHTS": str(fake)}
    result = run_cli("batch", config_for_fake(tmp_path), table, "--output", out, env=env)
    assert_clear_error(result, "exited with code 7", "ERROR: batch went wrong",
                       f"The run directory is kept: {out / 'engine'}", one_line=False)
    assert (out / "engine" / "in.pairs").read_text().count("create_atoms") == 4
