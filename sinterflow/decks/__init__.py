"""Deck templates and what belongs to each (ASE's "template" side): file names, rendering, parsing.

One module per kind of run: `pairs` (independent pairs, one atom type each) and `particles` (N particles of
any radii, any contacts). Both render a jinja template of templates/ with the contact-law properties below,
run through sinterflow.engine.run.run_deck, and read the dumps described in sinterflow.engine.dump.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import jinja2

from sinterflow.errors import EngineError
from sinterflow.paths import TEMPLATES_DIR, sinterflow_home
from sinterflow.physics.law import FLUID_LIMIT_INDEX, FORMULATION_INDEX
from sinterflow.physics.parameters import PairParameters
from sinterflow.physics.temperature import program_vector

TEMPERATURE_PROGRAM = "sinterTemperatureProgram"
"""The optional global vector of temperature programs (sinter_temperature_program.h); absent: isothermal."""



class _QuietBytecodeCache(jinja2.FileSystemBytecodeCache):
    """Jinja's compiled templates in sinterflow's cache directory (compiling the pair template costs about
    50 ms per process, loading it 1 ms); keyed by the template's source, so an edited template is compiled
    again.  A cache that cannot be read or written is skipped: the template is then compiled as without it."""

    def load_bytecode(self, bucket) -> None:
        try:
            super().load_bytecode(bucket)
        except (OSError, ValueError, EOFError):
            bucket.reset()

    def dump_bytecode(self, bucket) -> None:
        try:
            Path(self.directory).mkdir(parents=True, exist_ok=True)
            super().dump_bytecode(bucket)
        except OSError:
            pass


_ENV = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES_DIR)), undefined=jinja2.StrictUndefined,
                          keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True,
                          bytecode_cache=_QuietBytecodeCache(str(sinterflow_home() / "templates")))

# Deck property name -> how to get it from the PairParameters of a type pair (all peratomtypepair).
PROPERTIES: tuple[tuple[str, Callable[[PairParameters], float]], ...] = (
    ("sinterLoadingStiffness", lambda p: p.loading_stiffness),
    ("sinterUnloadingRatio", lambda p: p.unloading_ratio),
    ("sinterCohesionRatio", lambda p: p.cohesion_ratio),
    ("sinterPlasticityDepth", lambda p: p.plasticity_depth),
    ("sinterDamping", lambda p: p.damping),
    ("sinterAdhesion", lambda p: p.adhesion),
    ("sinterSurfaceTension", lambda p: p.surface_tension),
    ("sinterCompliance", lambda p: p.compliance),
    ("sinterFluidity", lambda p: p.fluidity),
    ("sinterSeparationDistance", lambda p: p.separation_distance),
    ("sinterFormulation", lambda p: FORMULATION_INDEX[p.formulation]),
    ("sinterFluidLimit", lambda p: FLUID_LIMIT_INDEX[p.fluid_limit]),
    ("sinterMassConservation", lambda p: 1 if p.mass_conservation else 0),
)


def property_matrices(matrix: Sequence[Sequence[PairParameters]]) -> list[dict]:
    """[{name, matrix}] for the deck: entry (i, j) of every property from the parameters of type pair i, j."""
    # a deck's matrix repeats few parameter sets (a batch deck of n pairs: n in n x n entries): each is
    # formatted once per property (the same text; formatting every entry cost 16 ms of a 25-pair launch), and
    # the entries are looked up by one map over the cells' indices into the distinct sets (a loop over the
    # 625 entries of each of 13 properties cost 7 ms per 25-pair deck, a calibration 0.2 s)
    distinct: list[PairParameters] = []
    where: dict[int, int] = {}
    cells = []
    for row in matrix:
        for params in row:
            k = where.get(id(params))
            if k is None:
                k = where[id(params)] = len(distinct)
                distinct.append(params)
            cells.append(k)
    out = []
    for name, get in PROPERTIES:
        texts = ["%.17g" % get(params) for params in distinct]
        out.append({"name": name, "matrix": " ".join(map(texts.__getitem__, cells))})
    return out


def temperature_program_command(matrix: Sequence[Sequence[PairParameters]]) -> str:
    """The deck line holding the temperature programs of the type pairs, or '' when every pair is isothermal
    (the deck, and so the run, is then exactly what it was without programs)."""
    n = len(matrix)
    tables: list = []
    index = [[0] * n for _ in range(n)]
    for i in range(n):
        for j in range(n):
            table = matrix[i][j].temperature_factors
            if table is None:
                continue
            if table not in tables:
                tables.append(table)
            index[i][j] = tables.index(table) + 1
    if not tables:
        return ""
    values = ["%.17g" % v for v in program_vector(n, index, tables)]
    rows = [" ".join(values[k:k + 8]) for k in range(0, len(values), 8)]
    body = " &\n    ".join(rows)
    return (f"# temperature programs: C1/C1_ref and gamma/gamma_ref against time, per type pair\n"
            f"fix             {TEMPERATURE_PROGRAM} all property/global {TEMPERATURE_PROGRAM} vector &\n    {body}")


def render(template: str, **context) -> str:
    """Render templates/<template> with the context (every variable must be defined)."""
    try:
        return _ENV.get_template(template).render(**context)
    except jinja2.UndefinedError as exc:
        raise EngineError(f"The deck template {TEMPLATES_DIR / template} uses an undefined variable ({exc}).",
                          fix="correct the template.") from exc
