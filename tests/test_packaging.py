"""A wheel built from the sdist carries templates/, data/ and configs/, and runs `sinterflow simulate` elsewhere."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from sinterflow.paths import PACKAGE_DIR, PROJECT_DIR


def test_every_python_package_is_listed_for_the_wheel():
    """pyproject.toml lists packages explicitly (to map templates/, data/, configs/ into the wheel)."""
    from setuptools.config.pyprojecttoml import read_configuration

    listed = set(read_configuration(PROJECT_DIR / "pyproject.toml")["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(PROJECT_DIR).parts) for p in PACKAGE_DIR.rglob("__init__.py")}
    assert found <= listed, f"add {sorted(found - listed)} to [tool.setuptools] packages in pyproject.toml"
    for mapped in ("templates", "data", "configs"):
        assert f"sinterflow.{mapped}" in listed


def _run(*args, **kwargs) -> subprocess.CompletedProcess:
    result = subprocess.run([str(a) for a in args], capture_output=True, text=True, timeout=600, **kwargs)
    assert result.returncode == 0, (args, result.stdout[-3000:], result.stderr[-3000:])
    return result


@pytest.mark.slow
@pytest.mark.engine
def test_wheel_from_sdist_simulates_from_another_directory(tmp_path, engine):
    # sdist from the checkout, wheel from the unpacked sdist: both offline (setuptools and wheel of this env)
    _run(sys.executable, "-c", "import sys; from setuptools import build_meta; build_meta.build_sdist(sys.argv[1])",
         tmp_path / "dist", cwd=PROJECT_DIR)
    sdist = next((tmp_path / "dist").glob("sinterflow-*.tar.gz"))
    with tarfile.open(sdist) as archive:
        archive.extractall(tmp_path / "src")  # our own sdist, just built
    source = next((tmp_path / "src").iterdir())
    _run(sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", tmp_path / "wheels",
         source)
    wheel = next((tmp_path / "wheels").glob("sinterflow-*.whl"))

    # a fresh venv: sinterflow only from the wheel; the heavy dependencies from this interpreter's site-packages
    # directories (plain path lines in a .pth file: the .pth files there, e.g. an editable sinterflow, are not run)
    venv = tmp_path / "venv"
    _run(sys.executable, "-m", "venv", "--without-pip", venv)
    site = Path(_run(venv / "bin" / "python", "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])")
                .stdout.strip())
    outer = [p for p in sys.path if Path(p).name in ("site-packages", "dist-packages") and Path(p).is_dir()]
    (site / "outer_site.pth").write_text("".join(f"{p}\n" for p in outer))
    _run(sys.executable, "-m", "pip", "--python", venv / "bin" / "python", "install", "--no-deps", "--no-index", "-q",
         wheel)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    probe = _run(venv / "bin" / "python", "-c", "import sinterflow, sinterflow.paths as p; "
                 "print(sinterflow.__file__); print(p.TEMPLATES_DIR); print(p.DATA_DIR); print(p.CONFIGS_DIR)",
                 cwd=elsewhere).stdout.split()
    for path in probe:
        assert Path(path).is_relative_to(site), (path, site)
    assert (Path(probe[1]) / "pairs.in.j2").is_file() and (Path(probe[2]) / "materials.yaml").is_file()
    assert (Path(probe[2]) / "neck_growth" / "INDEX.md").is_file()

    env = {**os.environ, "SINTERFLOW_HOME": os.environ.get("SINTERFLOW_HOME", str(Path.home() / ".cache/sinterflow")),
           "SINTERFLOW_LIGGGHTS": str(engine.path)}
    script = venv / "bin" / "sinterflow"
    # a shipped config by name, resolved from the package, and a copy of one outside any checkout
    by_name = _run(script, "simulate", "pa12_virgin", "--t-end", "2", "--output", elsewhere / "by_name",
                   cwd=elsewhere, env=env)
    assert "final a/R" in by_name.stdout
    shutil.copy(Path(probe[3]) / "ps_r30.yaml", elsewhere / "mine.yaml")
    _run(script, "simulate", "mine.yaml", "--output", elsewhere / "copied", cwd=elsewhere, env=env)
    for run in ("by_name", "copied"):
        assert (elsewhere / run / "curve.csv").is_file() and (elsewhere / run / "summary.json").is_file()
    # the shipped configs' measured curves are found inside the package too (what calibrate reads)
    data = _run(venv / "bin" / "python", "-c", "from sinterflow.config import load_config; "
                "from sinterflow.paths import CONFIGS_DIR; "
                "print(load_config(CONFIGS_DIR / 'pa12_virgin.yaml').calibration.data[0].path)",
                cwd=elsewhere).stdout.strip()
    assert Path(data).is_relative_to(site) and Path(data).is_file(), data
