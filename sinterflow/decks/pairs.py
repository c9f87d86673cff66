"""The pairs deck: independent two-particle contacts in one LIGGGHTS run (templates/pairs.in.j2).

Pair k has atom type k + 1 and its own parameters; its atoms are created in order, so they get ids 2k + 1
(radius R1, at x = -(1 - 1e-5) R1) and 2k + 2 (radius R2, at x = +(1 - 1e-5) R2); pairs sit 4 R_max apart
in y and never touch, so each evolves exactly as it would alone. When a pair conserves mass (its radii
grow in the run), the deck also dumps every atom's centre and radius (ATOM_DUMP_NAME).

Halting (`halt=True`, the default): the deck runs one output interval at a time.  A pair whose overlap moved
by at most HALT_TOLERANCE · D over the last interval and whose particles approach by less than that per interval
is at rest (fully merged, δp at δf, or at rest for another reason): at a fixed point of the law, so every later
output equals that one.  The deck prints the step at which each pair comes to rest (its test reads only that
pair's atoms, so the step does not depend on the other pairs of the deck: batch = single run, bit for bit), parks
the pair (its particles set apart, at rest and out of the integrated group, so that it has no contact, is not
moved by the force of its last step, and costs nothing while the others run on: a deck costs the sum of its
pairs' steps, not its slowest pair's steps times their number) and stops once every pair is at rest.  Only a
pair whose law does not change in time can come to rest: one with a temperature program (C1(t), γ(t)) or growing
radii (mass conservation) runs to the end.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sinterflow.decks import property_matrices, render, temperature_program_command
from sinterflow.engine.dump import (
    CONTACT_COMPUTE_COMMAND,
    atom_dump_command,
    local_dump_command,
    read_atom_dump,
    read_local_dump,
)
from sinterflow.physics.law import INITIAL_OVERLAP
from sinterflow.physics.parameters import PairParameters, StepSchedule

TEMPLATE = "pairs.in.j2"
DECK_NAME = "in.pairs"
DUMP_NAME = "contacts.dump"
ATOM_DUMP_NAME = "atoms.dump"


def dumps_atoms(pairs: list[PairParameters]) -> bool:
    """Whether the deck of these pairs dumps the atoms (their radii change when a pair conserves mass)."""
    return any(p.mass_conservation for p in pairs)


# A pair whose overlap moves by at most this fraction of its D over one output interval (and whose particles
# approach by less than that per interval) is at rest: a merged PA12 pair flickers by 2e-16 D, one rounding
# step of the overlap, while a sintering one moves by more than 1e-6 D.
HALT_TOLERANCE = 1e-12
# the line the engine's fix sinter/rest (sinterflow/engine/liggghts/fix_sinter_rest.cpp), which tests and parks
# the pairs, prints for a pair at rest, followed by the pair's number (from 1) and the step
HALT_MARKER = "sinterflow: at rest from here on: pair"


def pair_atoms(num_pairs: int) -> list[tuple[int, int]]:
    """The atom ids of each pair, in the order the template creates them."""
    return [(2 * k + 1, 2 * k + 2) for k in range(num_pairs)]


def render_deck(pairs: list[PairParameters], *, dt: float, steps_per_output: int, outputs: int,
                liggghts_version: str = "3.8.0", halt: bool = True, schedule: StepSchedule | None = None) -> str:
    """The LIGGGHTS input deck for independent pairs sharing one time step (or one StepSchedule: dt for its
    first early_outputs outputs, then dt_late; dt, steps_per_output and outputs are then the schedule's)."""
    if schedule is not None:
        dt, steps_per_output, outputs = schedule.dt, schedule.per_output, schedule.outputs
    late = None
    if schedule is not None and not schedule.constant:
        late = {"outputs": outputs - schedule.early_outputs, "dt": schedule.dt_late,
                "steps_per_output": schedule.per_output_late, "early_outputs": schedule.early_outputs,
                "early_steps": schedule.early_outputs * schedule.per_output,
                "dumps": ["curve", "radii"] if dumps_atoms(pairs) else ["curve"]}
    r_max = max(max(p.radius, p.second_radius) for p in pairs)
    spacing = 4.0 * r_max
    n = len(pairs)
    matrix = [[pairs[min(i, j)] for j in range(n)] for i in range(n)]
    margin = 3.0 * r_max
    ids = pair_atoms(n)
    context = {
        "pairs": [{"number": k + 1, "ids": ids[k], "diameters": (2 * p.radius, 2 * p.second_radius),
                   "density": p.density,
                   "x": (-(1.0 - INITIAL_OVERLAP) * p.radius, (1.0 - INITIAL_OVERLAP) * p.second_radius),
                   "y": k * spacing, "radius_sum": p.radius + p.second_radius,
                   "halt_change": HALT_TOLERANCE * p.diameter, "can_rest": can_rest(p),
                   "park": parked_x(p.radius, p.second_radius, margin)} for k, p in enumerate(pairs)],
        "spacing": spacing,
        "box": {"xlo": "%.17g" % -margin, "xhi": "%.17g" % margin, "ylo": "%.17g" % -margin,
                "yhi": "%.17g" % ((n - 1) * spacing + margin), "zlo": "%.17g" % -margin, "zhi": "%.17g" % margin},
        "skin": 0.1 * min(min(p.radius, p.second_radius) for p in pairs),
        "properties": property_matrices(matrix),
        "temperature_program": temperature_program_command(matrix),
        "dt": dt,
        "steps_per_output": steps_per_output,
        "steps": steps_per_output * outputs,
        "late": late,
        "thermo_every": max(steps_per_output, steps_per_output * max(1, outputs // 10)),
        "contact_compute": CONTACT_COMPUTE_COMMAND,
        "contact_dump": local_dump_command("curve", steps_per_output, DUMP_NAME),
        "atom_dump": atom_dump_command("radii", steps_per_output, ATOM_DUMP_NAME) if dumps_atoms(pairs) else "",
        "liggghts_version": liggghts_version,
        "outputs": outputs,
        "output_interval": steps_per_output * dt,
        "halt": ({"tolerance": f"{HALT_TOLERANCE:g}", "marker": HALT_MARKER}
                 if halt and any(can_rest(p) for p in pairs) else None),
    }
    return render(TEMPLATE, **context)


def parked_x(radius: float, second_radius: float, margin: float) -> tuple[float, float]:
    """x of a pair's two particles once it is at rest and parked: at the ends of the box (half-width margin =
    3 R_max), 6 R_max - 1.05 (R1 + R2) >= 3.9 R_max apart, well beyond contact and the neighbour skin (0.1 R_min),
    and 4 R_max from the next pair in y as before."""
    return -margin + 1.05 * radius, margin - 1.05 * second_radius


def can_rest(p: PairParameters) -> bool:
    """Whether the pair's law is the same at every time, so that a pair at rest stays at rest."""
    return not p.mass_conservation and p.temperature_factors is None


def rest_outputs(log_text: str, steps_per_output: int | StepSchedule) -> dict[int, int]:
    """{pair index (0-based): the output from which it is at rest} from a halting deck's engine log."""
    out = {}
    for line in log_text.splitlines():
        if line.startswith(HALT_MARKER):
            pair, step = line[len(HALT_MARKER):].split()[:2]
            if isinstance(steps_per_output, StepSchedule):
                out[int(pair) - 1] = steps_per_output.output_of_step(int(step))
            else:
                out[int(pair) - 1] = int(step) // steps_per_output
    return out


def read_pairs(run_dir: Path, num_pairs: int, num_outputs: int) -> dict[str, np.ndarray]:
    """Per-pair arrays (pairs, outputs) of CONTACT_VALUES, 'in_contact' and 'step' from the run's dump."""
    return read_local_dump(Path(run_dir) / DUMP_NAME, pair_atoms(num_pairs), num_outputs)


def read_radii(run_dir: Path, num_pairs: int, num_outputs: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, radii (pairs, outputs, 2) [m], centre distances (pairs, outputs) [m]) from the atom dump."""
    dump = read_atom_dump(Path(run_dir) / ATOM_DUMP_NAME, num_outputs)
    rows = dump.rows.reshape(num_outputs, 2 * num_pairs, -1)          # every block holds all atoms, by id
    radii = rows[:, :, 5].reshape(num_outputs, num_pairs, 2).transpose(1, 0, 2)
    centres = rows[:, :, 2:5].reshape(num_outputs, num_pairs, 2, 3)
    distance = np.linalg.norm(centres[:, :, 1] - centres[:, :, 0], axis=-1).T
    return dump.steps, radii, distance
