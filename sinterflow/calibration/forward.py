"""Forward models the calibration loop can call instead of the engine (the analytic law, for tests and checks).

A forward model is a callable ``model(parameters, datasets, t_end, output_interval)`` with ``parameters`` one
dict {name: value} per sample; it returns, per sample, per data set, a dict with ``time_s`` [s] and
``a_over_R`` [-] lists.  It carries ``hash`` and ``to_dict()`` so that run.json and calibration.json record
which model produced the curves.  The real LIGGGHTS engine stays the default of the loop.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np

from sinterflow.config import Config, DataSet
from sinterflow.physics import analytic


class AnalyticForwardModel:
    """The consistent formulation's analytic three-stage law max(a0, a1, a2)/R (spec §3b), capped at 2^(1/3)."""

    name = "analytic three-stage law (spec 3b)"

    def __init__(self, config: Config):
        self.compliance = float(config.material_values["compliance"])
        self.surface_tension = float(config.material_values["surface_tension"])
        text = f"{self.name}|{self.compliance!r}|{self.surface_tension!r}"
        self.hash = "analytic-" + hashlib.sha256(text.encode()).hexdigest()[:16]

    def to_dict(self) -> dict:
        """What produced the curves, for run.json and calibration.json."""
        return {"kind": "forward model", "name": self.name, "hash": self.hash, "compliance_1_per_Pa": self.compliance,
                "surface_tension_N_per_m": self.surface_tension}

    def curve(self, t: np.ndarray, radius: float, separation_distance: float, fluidity: float) -> np.ndarray:
        """a/R [-] at times t [s] for one radius [m], δc [m] and C1 [1/(Pa s)]."""
        return np.asarray(analytic.three_stage_neck_ratio(t, radius, self.compliance, self.surface_tension,
                                                          fluidity, separation_distance))

    def __call__(self, parameters: Sequence[dict], datasets: Sequence[DataSet], t_end: float,
                 output_interval: float) -> list[list[dict]]:
        """Per sample, per data set: {time_s, a_over_R} on the output grid 0, Δ, ..., t_end."""
        t = np.arange(0.0, t_end + 0.5 * output_interval, output_interval)
        return [[{"time_s": t.tolist(),
                  "a_over_R": self.curve(t, d.radius, p["separation_distance"], p["fluidity"]).tolist()}
                 for d in datasets] for p in parameters]
