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
    assert_clear_error(simulate(run_cli, config, tmp_path), "lies outside [1e-07, 0.001] m", path=config, line=3,
                       field="radius")


@pytest.mark.parametrize("value", ["0", "-3.2e-5", "-1"])
def test_zero_or_negative_radius_option(run_cli, tmp_path, value):
    config = write(tmp_path, BASE)
    err = assert_clear_error(simulate(run_cli, config, tmp_path, f"--radius={value}"), "lies outside",
                             field="--radius")
    assert "give --radius in [1e-07, 0.001] m" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("option, needle", [("--fluidity", "must be positive"),
                                            ("--separation-distance", "must be positive"),
                                            ("--t-end", "lies outside (0, 3600] s"),
                                            ("--timeout", "lies outside (0, 1e+06] s")])
def test_non_positive_numeric_options(run_cli, tmp_path, option, needle):
    config = write(tmp_path, BASE)
    assert_clear_error(simulate(run_cli, config, tmp_path, f"{option}=0"), needle, field=option)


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
    """configs/pa12_virgin.yaml copied to tmp_path: its relative data path no longer resolves; calibrate says so
    before any engine run (an engine that does not exist is never looked for)."""
    config = write(tmp_path, VIRGIN, "copied.yaml")
    relative = re.search(r"- file: (\S+)", VIRGIN).group(1)
    resolved = (tmp_path / relative).resolve()
    env = {**os.environ, "SINTERFLOW_LIGGGHTS": str(tmp_path / "no-engine")}
    err = assert_clear_error(run_cli("calibrate", config, "--output", tmp_path / "cal", env=env), "does not exist",
                             "relative to the config", path=config, line=DATA_LINE, field="calibration.data[0].file")
    assert str(resolved) in err
    assert not (tmp_path / "cal").exists()


@pytest.mark.engine
def test_simulate_and_batch_ignore_missing_calibration_data(run_cli, tmp_path, engine):
    """Only calibrate needs the measured curves: a shipped config copied elsewhere simulates as in the checkout."""
    config = write(tmp_path, VIRGIN.replace("t_end: 20.0", "t_end: 1.0"), "copied.yaml")
    result = simulate(run_cli, config, tmp_path)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "out" / "curve.csv").is_file()
    table = write(tmp_path, "fluidity,separation_distance\n2.7e-5,6.5e-7\n", "table.csv")
    result = run_cli("batch", config, table, "--output", tmp_path / "batch")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "batch" / "curves.csv").is_file()


def test_wrong_relative_data_path(run_cli, tmp_path):
    config = calibration_config(tmp_path, "../measured/typo.csv", curve=None)
    err = assert_clear_error(run_cli("calibrate", config, "--output", tmp_path / "cal"), "does not exist",
                             path=config, line=DATA_LINE, field="calibration.data[0].file")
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


def test_mixture_components_per_formulation(tmp_path):
    """calibration.max_components may name a formulation: that formulation gets its count, the other keeps 1."""
    from sinterflow.config import load_config

    per = ("num_samples: 50", "num_samples: 50\n  max_components: {reference: 3}")
    cal = load_config(calibration_config(tmp_path, replace=per)).calibration
    assert cal.max_components == {"reference": 3}
    assert cal.components("reference") == 3 and cal.components("consistent") == 1
    both = ("num_samples: 50", "num_samples: 50\n  max_components: 2")
    plain = load_config(calibration_config(tmp_path, replace=both))
    assert plain.calibration.components("reference") == plain.calibration.components("consistent") == 2


@pytest.mark.parametrize("value,needles,field", [
    ("{referenze: 2}", ("unknown key", "consistent", "reference"), "calibration.max_components.referenze"),
    ("{reference: two}", ("must be an integer",), "calibration.max_components.reference"),
    ("{reference: 0}", ("at least 1",), "calibration.max_components.reference"),
    ("{consistent: 60}", ("exceeds num_samples", "60"), "calibration.max_components.consistent"),
    ("60", ("exceeds num_samples", "60"), "calibration.max_components"),
    ("{}", ("empty mapping", "names no formulation", "{reference: 2}"), "calibration.max_components"),
])
def test_bad_mixture_components(run_cli, tmp_path, value, needles, field):
    config = calibration_config(tmp_path, replace=("num_samples: 50", f"num_samples: 50\n  max_components: {value}"))
    assert_clear_error(simulate(run_cli, config, tmp_path), *needles, path=config,
                       line=line_of(config.read_text(), "max_components"), field=field)


def test_unknown_calibrated_parameter(run_cli, tmp_path):
    bad = "viscosity: {param_min: 1.0e-7, param_max: 1.0e-3, log_scale: true}"
    config = calibration_config(tmp_path, replace=("fluidity: {param_min: 1.0e-7, param_max: 1.0e-3, log_scale: true}",
                                                   bad))
    assert_clear_error(simulate(run_cli, config, tmp_path), "unknown key", "fluidity", "separation_distance",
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


# The steps at which a dump writes, as LIGGGHTS runs a sinterflow deck: one run, or a halting deck's segments
# of one output each (`segment` at the first step, then `late_segment` after a `dump_modify ... every` to the
# later, larger step; each loop's run follows its label); shared with the fakes of test_particle_input.
DECK_STEPS = r'''
def output_steps(deck, every, dump="curve"):
    import re
    runs = [int(r) for r in re.findall(r"^run\s+(\d+)", deck, re.M) if int(r) > 0]
    segments = re.search(r"^variable\s+segment\s+loop\s+(\d+)", deck, re.M)
    late = re.search(r"^variable\s+late_segment\s+loop\s+(\d+)", deck, re.M)
    if segments:   # a halting deck: each loop's run follows its label (the late loop stands first in the deck)
        runs = [int(re.search(r"^label\s+" + name + r"\s*$.*?^run\s+(\d+)", deck, re.M | re.S).group(1))
                for name in ("next_output", "next_late_output") if re.search(r"^label\s+" + name + r"\s*$", deck, re.M)]
    modify = re.search(r"^dump_modify\s+" + dump + r"\s+every\s+(\d+)", deck, re.M)
    first = int(segments.group(1)) * runs[0] if segments else runs[0]
    later = 0
    if modify:
        later = (int(late.group(1)) * runs[1] if late else 0) if segments else sum(runs[1:])
    late_every = int(modify.group(1)) if modify else every
    return [*range(0, first + 1, every), *range(first + late_every, first + later + 1, late_every)]
'''
# A python fake engine: reads the deck like LIGGGHTS would and writes a syntactically valid local dump
# with one block per output, its columns read from the deck's dump command (sinterflow.engine.dump.CONTACT_COLUMNS);
# VALUE is the four value columns of the block at BAD_BLOCK.
FAKE_DUMP = DECK_STEPS + r'''
import re, sys
args = sys.argv[1:]
deck = open(args[args.index("-in") + 1]).read()
match = re.search(r"^dump\s+curve\s+all\s+local\s+(\d+)\s+(\S+)\s+(.+)$", deck, re.M)
every, dump_file, columns = int(match.group(1)), match.group(2), match.group(3).strip()
steps = output_steps(deck, every)
open(args[args.index("-log") + 1], "w").write("LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, fake)\n")
with open(dump_file, "w") as out:
    for k, step in enumerate(steps):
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


# ----------------------------------------------------------------------------- hostile and out-of-range input
# Every case is refused before any engine run: SINTERFLOW_LIGGGHTS points at nothing, so a case that got as far
# as locating the engine would fail with a different message.


def no_engine(tmp_path: Path) -> dict:
    return {**os.environ, "SINTERFLOW_LIGGGHTS": str(tmp_path / "no-engine")}


def base_with(old: str, new: str) -> str:
    assert BASE.count(old) == 1, old
    return BASE.replace(old, new)


HOSTILE_CONFIGS = [
    ("empty_value", base_with("radius: 32.1e-6", "radius:"), ("must be a number in m, got nothing",), "radius"),
    ("huge_integer", base_with("radius: 32.1e-6", "radius: 1" + "0" * 400), ("401-digit integer",), "radius"),
    ("tiny_radius", base_with("radius: 32.1e-6", "radius: 1e-300"), ("lies outside [1e-07, 0.001] m",), "radius"),
    ("metre_radius", base_with("radius: 32.1e-6", "radius: 2.0"), ("lies outside [1e-07, 0.001] m",), "radius"),
    ("subnanometre_radius", base_with("radius: 32.1e-6", "radius: 3e-10"), ("lies outside",), "radius"),
    ("nan_radius", base_with("radius: 32.1e-6", "radius: .nan"), ("must be finite",), "radius"),
    ("inf_radius", base_with("radius: 32.1e-6", "radius: 1e999"), ("must be finite",), "radius"),
    ("unknown_tag", base_with("radius: 32.1e-6", "radius: !metres 32.1e-6"), ("YAML tag '!metres'",), "radius"),
    ("python_tag", base_with("radius: 32.1e-6", "radius: !!python/object/apply:os.system [ls]"),
     ("python/object/apply:os.system",), "radius"),
    ("recursive_alias", base_with("radius: 32.1e-6", "radius: &r [*r]"), ("refers to itself",), "radius[0]"),
    ("separation_above_radius", base_with("separation_distance: 6.5e-7", "separation_distance: 4.0e-5"),
     ("not smaller than the radius",), "parameters"),
    ("t_end_beyond_need", base_with("t_end: 1.0", "t_end: 86400"), ("lies outside (0, 3600] s", "one hour"),
     "t_end"),
    ("seed_beyond_32_bits", BASE + "calibration:\n  seed: 4294967296\n  data: [{file: c.csv, radius: 3e-5}]\n"
     "  parameters: {fluidity: {param_min: 1e-6, param_max: 1e-4}}\n", ("at most 4294967295",), "calibration.seed"),
]


@pytest.mark.parametrize("name,text,needles,field", HOSTILE_CONFIGS, ids=[c[0] for c in HOSTILE_CONFIGS])
def test_hostile_config_values(run_cli, tmp_path, name, text, needles, field):
    config = write(tmp_path, text)
    assert_clear_error(simulate(run_cli, config, tmp_path, env=no_engine(tmp_path)), *needles, path=config,
                       field=field)
    assert not (tmp_path / "out").exists()


def test_output_interval_below_the_time_step(run_cli, tmp_path):
    config = write(tmp_path, base_with("output_interval: 0.16666666666666666", "output_interval: 1.0e-6"))
    err = assert_clear_error(simulate(run_cli, config, tmp_path, env=no_engine(tmp_path)),
                             "shorter than the time step", field="output_interval")
    assert "output_interval >= 3.6" in err  # Δt = tc/50 = 3.6e-5 s for this PA12 pair


def test_engine_steps_are_bounded(run_cli, tmp_path):
    # PS at R = 1 µm: tc ~ 6e-7 s; one hour would be ~3e11 steps
    text = base_with("radius: 32.1e-6", "radius: 1.0e-6").replace("t_end: 1.0", "t_end: 3600") \
        .replace("separation_distance: 6.5e-7", "separation_distance: 1.0e-8") \
        .replace("output_interval: 0.16666666666666666", "output_interval: 1.0")
    config = write(tmp_path, text)
    assert_clear_error(simulate(run_cli, config, tmp_path, env=no_engine(tmp_path)), "engine steps", field="t_end")


def test_engine_steps_held_by_a_stiff_branch_name_it(run_cli, tmp_path):
    """k2max = 1e12 k1 holds the step to tc2/5 = 2.9e-10 s: the error names the unloading ratio and its fix, before
    any engine run, and leaves no output."""
    config = write(tmp_path, BASE + "contact:\n  unloading_ratio: 1.0e12\n")
    err = assert_clear_error(simulate(run_cli, config, tmp_path, env=no_engine(tmp_path)), "engine steps",
                             "stiffest branch", "lower contact.unloading_ratio", field="contact.unloading_ratio")
    assert "Δt = 2.9" in err and "e-10 s" in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("option,value,needle", [
    ("--radius", "inf", "must be a finite number in m"), ("--radius", "nan", "must be a finite number in m"),
    ("--radius", "2", "lies outside [1e-07, 0.001] m"), ("--t-end", "inf", "must be a finite number in s"),
    ("--t-end", "1e6", "lies outside (0, 3600] s"), ("--fluidity", "inf", "must be a finite number"),
    ("--separation-distance", "1e-4", "not smaller than the radius"),
])
def test_hostile_options(run_cli, tmp_path, option, value, needle):
    config = write(tmp_path, BASE)
    assert_clear_error(simulate(run_cli, config, tmp_path, f"{option}={value}", env=no_engine(tmp_path)), needle)
    assert not (tmp_path / "out").exists()


def test_billion_laughs_fails_fast(run_cli, tmp_path):
    """A ~300-byte config of nested aliases (each level 8x more) is refused in well under a second of work."""
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, level in zip("abcdefgh", "bcdefghi"):
        lines.append(f"{level}: &{level} [" + ",".join([f"*{prev}"] * 8) + "]")
    text = "\n".join(lines) + "\n"
    assert len(text) < 320
    config = write(tmp_path, text)
    from sinterflow.config import load_config
    from sinterflow.errors import ConfigError

    started = time.perf_counter()
    with pytest.raises(ConfigError, match="expands to more than 10000 values"):
        load_config(config)
    assert time.perf_counter() - started < 1.0
    assert_clear_error(simulate(run_cli, config, tmp_path), "nested YAML aliases", path=config)


def test_non_utf8_config_and_data_file(run_cli, tmp_path):
    config = tmp_path / "latin1.yaml"
    config.write_bytes(BASE.replace("state: virgin", "state: virgin  # \xb5m").encode("latin-1"))
    assert_clear_error(simulate(run_cli, config, tmp_path), "not UTF-8", "0xb5", path=config, line=2)
    bad = calibration_config(tmp_path, "data/latin1.csv", curve=None)
    (tmp_path / "data").mkdir(exist_ok=True)
    (tmp_path / "data" / "latin1.csv").write_bytes(b"# radius 30 \xb5m\ntime_s,a_over_R\n0,0.1\n1,0.3\n")
    assert_clear_error(run_cli("calibrate", bad, "--output", tmp_path / "cal", env=no_engine(tmp_path)),
                       "not UTF-8", path=tmp_path / "data" / "latin1.csv", line=1)


@pytest.mark.parametrize("header,needle", [("nan", "must be finite"), ("inf", "must be finite"),
                                           ("-3e-5", "lies outside"), ("30um", "is not a number")])
def test_bad_radius_in_a_data_header(run_cli, tmp_path, header, needle):
    curve = f"# particle_radius_R_m: {header}\ntime_s,a_over_R\n0,0.1\n1,0.3\n"
    data = tmp_path / "curve.csv"
    data.write_text(curve)
    assert_clear_error(run_cli("fit-frenkel", data, "--material", "PA12"), needle, path=data, line=1,
                       field="particle_radius_R_m")


def test_neck_ratio_far_above_coalescence_in_a_data_file(run_cli, tmp_path):
    config = calibration_config(tmp_path, "data/percent.csv", curve="time_s,a_over_R\n0,10\n1,30\n")
    assert_clear_error(run_cli("calibrate", config, "--output", tmp_path / "cal", env=no_engine(tmp_path)),
                       "far above full coalescence", "not percent", path=tmp_path / "data" / "percent.csv", line=2)


def test_duplicate_batch_column(run_cli, tmp_path):
    config = write(tmp_path, BASE)
    table = write(tmp_path, "fluidity,separation_distance,fluidity\n2.7e-5,6.5e-7,3e-5\n", "table.csv")
    assert_clear_error(run_cli("batch", config, table, "--output", tmp_path / "out", env=no_engine(tmp_path)),
                       "appears twice", path=table, line=1, field="fluidity")


def test_batch_row_beyond_the_physical_bounds(run_cli, tmp_path):
    config = write(tmp_path, BASE)
    table = write(tmp_path, "radius,separation_distance\n3e-5,6.5e-7\n3e-5,4e-5\n", "table.csv")
    assert_clear_error(run_cli("batch", config, table, "--output", tmp_path / "out", env=no_engine(tmp_path)),
                       "row 3", "not smaller than the radius")


def test_output_path_that_is_a_file(run_cli, tmp_path, engine):
    config = write(tmp_path, BASE)
    target = tmp_path / "results.txt"
    target.write_text("the user's own file\n")
    result = run_cli("simulate", config, "--output", target)
    assert_clear_error(result, "exists and is not a directory", str(target))
    assert result.returncode == 5
    assert target.read_text() == "the user's own file\n"


def test_duplicate_or_unsafe_calibration_labels(run_cli, tmp_path):
    text = VIRGIN.replace("      radius: 32.1e-6\n", "      radius: 32.1e-6\n      label: \"a\\nb\"\n", 1)
    config = calibration_config(tmp_path, replace=None)
    config.write_text(re.sub(r"(- file: )\S+", r"\1data/curve.csv", text, count=1))
    assert_clear_error(run_cli("calibrate", config, "--output", tmp_path / "cal", env=no_engine(tmp_path)),
                       "line break", field="calibration.data")


# ----------------------------------------------------------------------------- a full or read-only disk

_PATCHED_CLI = """\
import errno, os, sys
real_fsync = os.fsync
def fsync(fd):
    raise OSError(errno.{code}, os.strerror(errno.{code}))
os.fsync = fsync
from sinterflow.cli import main
sys.argv = ["sinterflow", *sys.argv[1:]]
main()
"""


@pytest.mark.engine
@pytest.mark.parametrize("code,needle", [("ENOSPC", "the disk is full"), ("EROFS", "the file system is read-only")])
def test_full_or_read_only_disk_at_the_os_boundary(tmp_path, engine, code, needle):
    """os.fsync fails as a full (or read-only) disk makes it: one paragraph naming the file, no .tmp left."""
    import subprocess

    config = write(tmp_path, BASE)
    out = tmp_path / "out"
    result = subprocess.run([sys.executable, "-c", _PATCHED_CLI.format(code=code), "simulate", str(config),
                             "--output", str(out)], capture_output=True, text=True, timeout=120)
    err = assert_clear_error(result, needle, str(out), fix=True)
    assert result.returncode == 5
    assert not list(out.glob("*.tmp")) and not list(out.glob(".*.tmp"))
    assert not (out / "curve.csv").exists() and not (out / "curve.png").exists()
    assert "cannot write" in err


@pytest.fixture
def tiny_tmpfs(tmp_path):
    """A 16 KiB tmpfs mounted for the test (needs root, as CI has), unmounted afterwards."""
    import subprocess

    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root; test_full_or_read_only_disk_at_the_os_boundary covers the path")
    mount = tmp_path / "tiny"
    mount.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs", str(mount)], check=True)
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


@pytest.mark.engine
def test_a_real_full_disk_is_named(run_cli, tmp_path, engine, tiny_tmpfs):
    config = write(tmp_path, base_with("t_end: 1.0", "t_end: 20.0"))
    out = tiny_tmpfs / "out"
    result = run_cli("simulate", config, "--output", out)
    assert_clear_error(result, "the disk is full", one_line=False)
    assert "truncated" not in result.stderr
    assert not (out / "curve.csv").exists() and not (out / "summary.json").exists()
    assert not list(out.glob(".*.tmp"))


@pytest.mark.engine
def test_a_real_read_only_file_system_is_named(run_cli, tmp_path, engine, tiny_tmpfs):
    import subprocess

    (tiny_tmpfs / "out").mkdir()
    subprocess.run(["mount", "-o", "remount,ro", str(tiny_tmpfs)], check=True)
    config = write(tmp_path, BASE)
    result = run_cli("simulate", config, "--output", tiny_tmpfs / "out")
    assert_clear_error(result, "the file system is read-only", str(tiny_tmpfs / "out"))
    assert result.returncode == 5


# ----------------------------------------------------------------------------- fixes name options that exist


def _options_of(run_cli, command: str) -> set[str]:
    return set(re.findall(r"--[a-z][a-z-]+", run_cli(command, "--help").stdout))


def test_fix_messages_name_only_options_the_command_has(run_cli, tmp_path):
    config = write(tmp_path, BASE.replace("    separation_distance: 6.5e-7\n", ""))   # no δc: values_for fails
    table = write(tmp_path, "fluidity\n2.7e-5\n", "table.csv")
    cases = {
        "simulate": [("simulate", config, "--output", tmp_path / "o1"),
                     ("simulate", config, "--output", tmp_path / "o1", "--t-end", "1e9")],
        "batch": [("batch", config, table, "--output", tmp_path / "o2"),
                  ("batch", write(tmp_path, BASE), table, "--output", tmp_path / "o2", "--t-end", "-1")],
        "fit-frenkel": [("fit-frenkel", write(tmp_path, "time_s,a_over_R\n0,0.1\n1,0.2\n", "c.csv"))],
    }
    for command, invocations in cases.items():
        options = _options_of(run_cli, command)
        for args in invocations:
            result = run_cli(*args, env=no_engine(tmp_path))
            err = assert_clear_error(result, fix=True)
            named = set(re.findall(r"--[a-z][a-z-]+", err.split("Fix:", 1)[1]))
            named -= {f"--{w}" for w in ("help",)}
            # an option of another command may be named only together with that command's name
            foreign = {o for o in named - options if not re.search(r"\b(simulate|batch|calibrate)\b.*" + o, err)}
            assert not foreign, (command, foreign, err)


# ----------------------------------------------------------------------------- a user's own materials

GOOD_PROPERTY = "{value: 0.04, unit: N/m, source: my datasheet}"


@pytest.mark.parametrize("surface_tension,needles,field", [
    ("{value: 0.04, unit: N/m}", ("has no 'source'",), "materials.Mine.surface_tension"),
    ("{value: 40, unit: mN/m, source: datasheet}", ("must be 'N/m' (SI)",), "materials.Mine.surface_tension.unit"),
    ("{value: 0.04, unit: N/m, source: datasheet, 2025}", ("unknown key",), "materials.Mine.surface_tension.2025"),
    ("{value: -0.04, unit: N/m, source: datasheet}", ("lies outside",), "materials.Mine.surface_tension.value"),
    ("{value: .inf, unit: N/m, source: datasheet}", ("must be finite",), "materials.Mine.surface_tension.value"),
    ("0.04", ("must be {value: V, unit: N/m, source: TEXT}",), "materials.Mine.surface_tension"),
])
def test_user_materials_file_is_validated_like_the_shipped_one(run_cli, tmp_path, surface_tension, needles, field):
    mats = write(tmp_path, "materials:\n  Mine:\n    surface_tension: " + surface_tension + "\n"
                 "    compliance: {value: 2.58e-10, unit: 1/Pa, source: paper Table 2}\n", "mats.yaml")
    config = write(tmp_path, BASE.replace("material: PA12", "material: Mine"))
    assert_clear_error(simulate(run_cli, config, tmp_path, "--materials", mats, env=no_engine(tmp_path)), *needles,
                       path=mats, line=3, field=field)


def test_user_material_errors(run_cli, tmp_path):
    mats = write(tmp_path, "materials:\n  Mine:\n    surface_tension: " + GOOD_PROPERTY + "\n", "mats.yaml")
    config = write(tmp_path, BASE.replace("material: PA12", "material: Mine"))
    env = no_engine(tmp_path)
    assert_clear_error(simulate(run_cli, config, tmp_path, "--materials", mats, env=env), "has no compliance",
                       path=mats, field="materials.Mine")
    assert_clear_error(simulate(run_cli, config, tmp_path, "--materials", tmp_path / "nope.yaml", env=env),
                       "does not exist", field="--materials")
    assert_clear_error(simulate(run_cli, config, tmp_path, env=env), "unknown material 'Mine'", "--materials FILE",
                       path=config, line=1, field="material")
    inline = write(tmp_path, BASE.replace("material: PA12", "material: {surface_tension: " + GOOD_PROPERTY + "}"),
                   "inline.yaml")
    assert_clear_error(simulate(run_cli, inline, tmp_path, env=env), "has no compliance", path=inline, line=1,
                       field="material")
    by_key = write(tmp_path, BASE.replace("material: PA12", "material: Mine\nmaterials: missing.yaml"), "key.yaml")
    assert_clear_error(simulate(run_cli, by_key, tmp_path, env=env), "does not exist", path=by_key,
                       field="materials")


def test_fit_frenkel_without_a_known_material(run_cli, tmp_path):
    data = write(tmp_path, "# material: Unobtainium\n# particle_radius_R_m: 3e-5\ntime_s,a_over_R\n0,0.1\n1,0.3\n",
                 "u.csv")
    assert_clear_error(run_cli("fit-frenkel", data), "unknown material 'Unobtainium'", "--surface-tension",
                       path=data, field="material")
    data.write_text("# particle_radius_R_m: 3e-5\ntime_s,a_over_R\n0,0.1\n1,0.3\n")
    assert_clear_error(run_cli("fit-frenkel", data), "names no material", "# material: NAME", path=data,
                       field="material")


def test_readme_key_list_is_the_key_table():
    """README.md's configuration table is generated from sinterflow.config.KEYS (one source for every default)."""
    from sinterflow.config import keys_markdown
    from sinterflow.paths import PROJECT_DIR

    readme = (PROJECT_DIR / "README.md").read_text()
    table = readme.split("<!-- keys:start -->\n", 1)[1].split("\n<!-- keys:end -->", 1)[0]
    assert table == keys_markdown(), "regenerate the README table from sinterflow.config.keys_markdown()"


def test_key_table_drives_the_defaults_and_bounds(tmp_path):
    """The dataclass defaults and the parser's bounds come from KEYS: change a Key, both follow."""
    import dataclasses

    from sinterflow.config import KEYS, CalibrationSettings, load_config

    fields = {f.name: f.default for f in dataclasses.fields(CalibrationSettings)}
    for key in KEYS:
        if key.name.startswith("calibration.") and key.kind != "block":
            assert fields[key.leaf] == key.default, key.name
    cfg = load_config(write(tmp_path, BASE.replace("t_end: 1.0\n", "")))
    assert cfg.t_end == next(k.default for k in KEYS if k.name == "t_end")
    assert cfg.timeout_s == next(k.default for k in KEYS if k.name == "engine.timeout_s")


def test_bench_refuses_an_unknown_option_before_measuring(capsys):
    """`python -m sinterflow.bench --hlep` (or a --json without its file) says so and measures nothing;
    --help prints the usage (an unknown option used to start the whole half-hour bench)."""
    from sinterflow import bench

    assert bench.main(["--no-paper", "--hlep"]) == 2
    assert "unknown option or missing value at '--hlep'" in capsys.readouterr().err
    assert bench.main(["--json"]) == 2
    for bad in (["--bed-time", "abc"], ["--bed-time", "inf"], ["--bed-time", "-1"], ["--bed-realisations", "2.5"]):
        assert bench.main(["--no-paper", *bad]) == 2, bad
        assert "needs a positive" in capsys.readouterr().err
    assert bench.main(["--help"]) == 0
    assert "--no-calibration" in capsys.readouterr().out
