"""Property-based fuzzing of the config and data-file readers: any input loads or raises ConfigError, nothing else.

Three generators: arbitrary YAML-ish text, a valid config with one value replaced by arbitrary YAML data (the
likeliest user mistake), and arbitrary measured-curve files.  Example counts are kept moderate (a few seconds).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from sinterflow.config import load_config, read_curve
from sinterflow.errors import ConfigError

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

VALID = {
    "material": "PA12", "state": "virgin", "radius": 3.21e-5, "formulation": "consistent",
    "parameters": {"consistent": {"separation_distance": 6.5e-7, "fluidity": 2.7e-5}},
    "t_end": 1.0, "output_interval": 0.1, "contact": {"restitution": 0.1}, "engine": {"timeout_s": 60.0},
    "calibration": {"data": [{"file": "curve.csv", "radius": 3.21e-5}],
                    "parameters": {"fluidity": {"param_min": 1e-6, "param_max": 1e-4, "log_scale": True}},
                    "num_samples": 8, "seed": 1},
}
CURVE = "# particle_radius_R_m: 3.21e-5\ntime_s,a_over_R\n0,0.1\n1,0.3\n2,0.4\n"

scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=20))
yaml_data = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                          st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                         max_leaves=12)
# text built from YAML's own punctuation, so that anchors, aliases, tags, flow and block syntax all appear
yaml_text = st.text(alphabet=st.sampled_from(list("ab01.-e:&*!{}[],|>'\"#%@ \n\t\\") + ["\x00", "µ", "\udcff"]),
                    max_size=120)


def _paths(value, prefix=()):
    """Every (path, value) of a nested dict/list."""
    yield prefix, value
    if isinstance(value, dict):
        for key, child in value.items():
            yield from _paths(child, prefix + (key,))
    elif isinstance(value, list):
        for i, child in enumerate(value):
            yield from _paths(child, prefix + (i,))


PATHS = [p for p, _ in _paths(VALID) if p]


def _replaced(path, new):
    import copy

    config = copy.deepcopy(VALID)
    target = config
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = new
    return config


def _load(text: str | bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "curve.csv").write_text(CURVE)
        path = Path(tmp) / "config.yaml"
        path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "surrogateescape"))
        try:
            load_config(path)
        except ConfigError as exc:
            assert str(exc).startswith(str(path)) and "\n" not in str(exc).strip()


def test_the_unmutated_config_loads():
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "curve.csv").write_text(CURVE)
        path = Path(tmp) / "config.yaml"
        path.write_text(yaml.safe_dump(VALID))
        assert load_config(path).calibration.num_samples == 8


@FUZZ
@given(text=yaml_text)
def test_arbitrary_text_loads_or_raises_config_error(text):
    _load(text)


@FUZZ
@given(path=st.sampled_from(PATHS), new=yaml_data)
@example(path=("parameters",), new={"\n": None})  # found by this test: a key holding a line break
def test_one_replaced_value_loads_or_raises_config_error(path, new):
    _load(yaml.safe_dump(_replaced(path, new), allow_unicode=True))


@FUZZ
@given(raw=st.binary(max_size=60))
def test_arbitrary_bytes_in_a_config_load_or_raise_config_error(raw):
    _load(b"material: PA12\nradius: " + raw + b"\n")


cells = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers().map(str),
                  st.text(alphabet="0123456789.-+eEnaif ", max_size=12))
rows = st.lists(st.lists(cells, min_size=0, max_size=3).map(",".join), max_size=8)
headers = st.lists(st.sampled_from(["# particle_radius_R_m: 3e-5", "# particle_radius_R_m: nan",
                                    "# particle_radius_R_m:", "# particle_radius_R_m: 1e999", "# material: PS",
                                    "# material:", "# state: aged-1", "#", "time_s,a_over_R", "a_over_R,time_s"]),
                   max_size=4)


@FUZZ
@given(header=headers, body=rows, radius=st.one_of(st.none(), st.just(3e-5)))
def test_arbitrary_curve_files_load_or_raise_config_error(header, body, radius):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "curve.csv"
        path.write_text("\n".join(header + body) + "\n")
        try:
            data = read_curve(path, radius=radius)
        except ConfigError:
            return
        assert len(data.time_s) == len(data.neck_ratio) > 0
        assert all(b > a for a, b in zip(data.time_s, data.time_s[1:]))
        assert 1e-7 <= data.radius <= 1e-3
