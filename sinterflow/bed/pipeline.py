"""`sinterflow bed`: plan (before any engine run) → deposition → sintering → results, figures, summary.json."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from sinterflow.bed import results as res
from sinterflow.bed.plan import BedPlan
from sinterflow.bed.run import (
    REALISATIONS_DIR,
    _echo,
    gravity_text,
    merged_dumps,
    realisation_dir,
    run_stages,
    sinter_realisation,
)
from sinterflow.bed.sizes import volume_quantiles
from sinterflow.engine.profile import Engine
from sinterflow.fileio import write_json

RESULT_NAMES = ("bed.csv", "summary.json", "radii.csv", "bed_atoms.dump", "contacts", "vtk", "figures",
                "realisations.csv", REALISATIONS_DIR)
ENSEMBLE_CSV = "realisations.csv"


def write_results(plan: BedPlan, output: Path, info: dict, *, figure_formats: tuple[str, ...] = ("png",),
                  plot: bool = True) -> dict:
    """bed.csv, contacts/, bed_atoms.dump, vtk/, radii.csv, figures and the summary (returned, not yet written)."""
    atoms, contacts = merged_dumps(output, plan)
    table, per_output = res.bed_table(plan, atoms, contacts)
    res.write_bed_csv(output / "bed.csv", table, plan)
    files = {"bed": "bed.csv", "radii": "radii.csv", "contacts": res.write_contact_tables(output / "contacts",
                                                                                         per_output, plan)[0]
             .replace("0000", "NNNN")}
    files.update(res.write_atom_files(output, plan, atoms, per_output))
    res.write_radii(output / "radii.csv", plan)
    figures = {}
    if plot:
        from sinterflow.bed.figures import save_bed_figures

        snapshots = [(0.0, atoms[0]), (float(table[-1, 0]), atoms[-1])]
        figures = save_bed_figures(output / "figures", table, per_output, snapshots, figure_formats,
                                   renderer=plan.settings.renderer) or {}
    times, packing = table[:, 0], table[:, 1]
    target = plan.settings.target_packing
    sampled = volume_quantiles(plan.radii)
    requested = plan.settings.sizes.requested_quantiles()
    return {
        "units": "SI (m, s, kg, N, Pa, J); ratios dimensionless",
        "particles": int(len(plan.radii)),
        "box_m": plan.layout.box.tolist(), "lateral_boundary": plan.lateral,
        "sizes": {"requested": requested, "sampled": sampled,
                  "relative_difference": {k: (None if requested.get(k) in (None, 0) else
                                              sampled[k] / requested[k] - 1.0) for k in sampled}},
        "radius_classes_m": plan.layout.class_radii.tolist(),
        "settled_packing_fraction": float(packing[0]), "final_packing_fraction": float(packing[-1]),
        "target_packing_fraction": target,
        "time_to_target_packing_s": None if target is None else res.time_to_reach(times, packing, target),
        "settled_layer_height_m": float(table[0, 2]), "final_linear_shrinkage": float(table[-1, 3]),
        "final_neck_ratio_mean": res.finite(float(table[-1, 6])),
        "settled_overlaps": (info.get("deposition") or {}).get("overlaps"),
        "initial_plastic_overlap": "each contact starts from delta_p = 0 at its settled overlap; its first step "
                                   "puts delta_p on the virgin loading branch, as a pair run does from "
                                   "INITIAL_OVERLAP",
        "deposition": info.get("deposition"),
        "force_scale": {"s": plan.force_scale, "definition": "Fa / (pi gamma D) of the reference pair (D = D50 "
                        "requested)", "sintering_gravity": gravity_text(plan),
                        "sintering_gravity_m_s2": plan.sintering_gravity},
        "timestep_s": plan.dt, "steps_per_output": plan.steps_per_output, "outputs": plan.outputs,
        "t_end_s": float(times[-1]), "output_interval_s": plan.output_interval,
        "contact": {"friction": plan.settings.friction, "rolling_friction": plan.settings.rolling_friction,
                    "tangential_stiffness_ratio": plan.settings.tangential_ratio,
                    "deposition_youngs_modulus_Pa": plan.settings.deposition_youngs_modulus,
                    "deposition_restitution": plan.settings.deposition_restitution,
                    "poisson_ratio": plan.poisson_ratio},
        "parameters": plan.reference.to_dict(),
        "ranks": info.get("ranks"), "resumed": info.get("resumed"), "sintering": info.get("sintering"),
        "files": {**files, "figures": figures, "restart": "restart/bed.<step>.restart",
                  "decks": ["deposit/in.deposit", "sinter/segment_NN/in.sinter"],
                  "logs": ["deposit/log.liggghts", "sinter/segment_NN/log.liggghts"]},
    }


def run_bed(plan: BedPlan, output: str | Path, engine: Engine, *, cfg_raw: dict, config_file: str | None = None,
            ranks: int = 1, timeout_s: float = 600.0, resume: bool = False, figure_formats: tuple[str, ...] = ("png",),
            plot: bool = True, echo: Callable[[str], None] | None = _echo) -> dict:
    """Run a planned bed into output (already claimed by the caller); write every result; return the summary."""
    output = Path(output)
    started = time.perf_counter()
    for name in ("bed.csv", "summary.json"):
        (output / name).unlink(missing_ok=True)          # a failed run leaves no earlier result behind
    info = run_stages(plan, output, engine, cfg_raw=cfg_raw, ranks=ranks, timeout_s=timeout_s, resume=resume,
                      echo=echo)
    more = [sinter_realisation(plan, output, k, engine, ranks=ranks, timeout_s=timeout_s, resume=resume, echo=echo)
            for k in range(1, plan.settings.realisations)]
    summary = write_results(plan, output, info, figure_formats=figure_formats, plot=plot)
    if more:
        summary["realisations"] = write_realisations(plan, output, info, more, figure_formats=figure_formats,
                                                     plot=plot)
    summary.update({"wall_time_s": time.perf_counter() - started, "engine": engine.to_dict(),
                    "engine_hash": engine.hash, "config": {"file": config_file, "content": cfg_raw}})
    write_json(output / "summary.json", summary)
    return summary




def write_realisations(plan: BedPlan, output: Path, info: dict, more: list[dict], *,
                       figure_formats: tuple[str, ...] = ("png",), plot: bool = True) -> dict:
    """Each realisation's results (realisations/rNNN: bed.csv, contacts, dumps, summary.json), realisations.csv
    and figures/realisations.png; returns the summary's "realisations" entry."""
    from sinterflow.bed.ensemble import PERTURBATION_M, ensemble, ensemble_table, write_ensemble_csv
    from sinterflow.bed.figures import read_bed_table

    tables = [read_bed_table(output / "bed.csv")]
    for k, sintering in enumerate(more, start=1):
        sub = realisation_dir(output, k)
        sub_summary = write_results(plan, sub, {"ranks": info.get("ranks"), "sintering": sintering,
                                                "resumed": info.get("resumed")}, plot=False)
        sub_summary["realisation"] = {"index": k, "of": str(output / "settled.data"),
                                      "every_particle_moved_m": PERTURBATION_M}
        write_json(sub / "summary.json", sub_summary)
        tables.append(read_bed_table(sub / "bed.csv"))
    columns, rows = ensemble_table(tables)
    write_ensemble_csv(output / ENSEMBLE_CSV, columns, rows)
    figures: list[str] = []
    if plot:
        from sinterflow.bed.figures import save_realisations_figure

        figures = save_realisations_figure(output / "figures", tables, figure_formats)
    finals = {name: ensemble([float(t[name][-1]) for t in tables])
              for name in ("packing_fraction", "linear_shrinkage", "neck_ratio_mean")}
    return {"count": len(tables),
            "what": f"the settled layer itself (realisation 0, bed.csv) and {len(more)} copies with every particle "
                    f"moved by {PERTURBATION_M:g} m in a random direction (realisations/rNNN), each sintered "
                    "alike: the spread of a chaotic layer's densification, and the standard error of its mean",
            "final": finals, "files": {"table": ENSEMBLE_CSV, "directories": f"{REALISATIONS_DIR}/rNNN",
                                       "figure": figures}}
