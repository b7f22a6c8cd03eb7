"""The paper's two experiments, in-process, over seeds: SF, SF-DOBC and SF-iDOBC on the same wind per seed.

The flights run through mission.compare (one Monte-Carlo pipeline for compare, repro and report); this
module holds what is the paper's: its experiments, its published numbers and the table layout `repro` prints.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace

import numpy as np

from offboard_ctrl.config import ControllerConfig, load_controller_config, with_rbf_law
from offboard_ctrl.kinds import ControllerKind
from offboard_ctrl.selection import RECOMMENDED_ADAPTATION
from vehicle_interface.waypoints import MissionPlan
from sitl_plant.config import PlantConfig, load_plant_config
from vehicle_interface.vehicle import VehicleParams, load_vehicle

from .statistics import reduction_pct

EXPERIMENTS = ("hover", "square")

# The paper's Tables 1 and 2 (it reports SF-DOBC and SF-iDOBC only).
PAPER = {
    "hover": {"SF-DOBC": {"x": 0.374, "y": 0.794, "z": 0.177, "psi": 1.571},
              "SF-iDOBC": {"x": 0.038, "y": 0.058, "z": 0.027, "psi": 1.571}},
    "square": {"SF-DOBC": {"x": 14.261, "y": 13.501, "z": 0.179},
               "SF-iDOBC": {"x": 13.985, "y": 12.727, "z": 0.039}},
}


def parse_seeds(text: str):
    """'1-10' or '1,3,7' or '5' -> list of ints."""
    out = []
    for part in text.split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-", 1)
            if int(b) < int(a):
                raise argparse.ArgumentTypeError(f"bad seed range {part!r}")
            out.extend(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    if not out:
        raise argparse.ArgumentTypeError("no seeds")
    return out


def seeds_arg(text: str):
    """argparse type for --seeds."""
    try:
        return parse_seeds(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad seeds {text!r}: use 1-10 or 1,2,5") from None


def load_configs(plant_config=None, controller_config=None, adaptation=None, activation=None):
    """(plant config, its vehicle, controller config, its vehicle): the packaged defaults for None; `adaptation`,
    `activation` (the --adaptation / --activation flags; None: the file's) replace the controller config's."""
    plant_cfg = load_plant_config(plant_config)
    ctrl_cfg = with_rbf_law(load_controller_config(controller_config), adaptation, activation,
                            controller_config or "the packaged controller.yaml")
    return plant_cfg, load_vehicle(plant_cfg.vehicle), ctrl_cfg, load_vehicle(ctrl_cfg.vehicle)


def growth_remedy(law: str) -> str:
    """What to do about SF-iDOBC weights that keep growing under adaptation law `law`: the flag to pass."""
    if law == "paper":
        return (f"the paper's Eq. (36) has no leakage; pass --adaptation {RECOMMENDED_ADAPTATION} for bounded "
                f"weights (docs/adaptation.md)")
    if law != RECOMMENDED_ADAPTATION:
        return f"adaptation {law} does not bound them here; pass --adaptation {RECOMMENDED_ADAPTATION} (docs/adaptation.md)"
    return "see docs/adaptation.md (other laws: --adaptation emod, projection)"


def growth_warnings(weights: dict, law: str, baseline: str = "") -> list:
    """One warning line per channel whose weights keep growing ({ch: weight_growth(...)}), naming the remedy;
    `baseline`: text appended to the last line (e.g. SF-DOBC's IAE on the same seed)."""
    lines = [f"WARNING: SF-iDOBC weights of channel {ch} still growing at the end of the flight (||Theta|| "
             f"{w['final']:.3g}, max {w['max']:.3g}): the adaptation law ({law}) is not "
             f"converging" for ch, w in weights.items() if w["growing"]]
    if lines:
        lines.append("  remedy: " + growth_remedy(law) + (f"\n  {baseline}" if baseline else ""))
    return lines


def extended(plan: MissionPlan, duration_s: float | None) -> MissionPlan:
    """The plan with its last waypoint held until `duration_s` (None: unchanged)."""
    if duration_s is None or duration_s <= plan.duration_s:
        return plan
    wps = list(plan.waypoints)
    wps[-1] = replace(wps[-1], hold_s=wps[-1].hold_s + duration_s - plan.duration_s)
    return replace(plan, waypoints=tuple(wps))


def axes_of(experiment: str):
    return ("x", "y", "z", "psi") if experiment == "hover" else ("x", "y", "z")


@dataclass(frozen=True)
class Job:
    experiment: str
    plan: MissionPlan
    seed: int
    plant_cfg: PlantConfig
    vehicle: VehicleParams
    ctrl_cfg: ControllerConfig
    ctrl_vehicle: VehicleParams
    controllers: tuple


def weight_growth(theta_norm: np.ndarray) -> dict:
    """||Theta|| at the end, its maximum, and whether it is still growing: the mean over the last quarter of the
    flight exceeds 1 and 1.5 x the mean over the second quarter (windowed, so bounded weights that wander do not
    trip it; weights growing linearly give a ratio of about 2.3)."""
    if theta_norm.size == 0:
        return {"final": 0.0, "max": 0.0, "growing": False}
    q = max(theta_norm.size // 4, 1)
    early, late = float(theta_norm[q:2 * q].mean()), float(theta_norm[-q:].mean())
    return {"final": float(theta_norm[-1]), "max": float(theta_norm.max()),
            "growing": bool(late > 1.0 and late > 1.5 * early)}


def same_seed_baseline(plant_cfg: PlantConfig, ctrl_cfg: ControllerConfig, plan: MissionPlan, seed: int,
                       kind: str = ControllerKind.SF_DOBC) -> dict:
    """IAE per axis of `kind` flown in-process on the same plan, plant and seed (what a lockstep flight of it gives:
    the two paths agree bit for bit)."""
    from .inprocess import fly
    from .metrics import iae_per_axis
    flight = fly(plant_cfg, load_vehicle(plant_cfg.vehicle), ctrl_cfg, load_vehicle(ctrl_cfg.vehicle), kind, plan, seed)
    return iae_per_axis(flight.log, plan, include_psi=plan.name != "square")


def paper_summary(analyses: dict) -> dict:
    """{experiment: {controller: {'iae_mean': {axis}, 'iae_std': {axis}}}} (`repro --json`) from
    {experiment: mission.compare.analyze(...)}; std is the sample std (ddof 1), as everywhere."""
    return {exp: {c: {"iae_mean": {ax: a["iae"][c][ax]["mean"] for ax in a["axes"]},
                      "iae_std": {ax: a["iae"][c][ax]["std"] for ax in a["axes"]}} for c in a["controllers"]}
            for exp, a in analyses.items()}


def format_tables(analyses: dict, header: str) -> str:
    """Tables laid out like the paper's Tables 1 and 2, with the paper's numbers beside them, from
    {experiment: mission.compare.analyze(...)}: mean +- std (ddof 1), reductions of the means, the no-wind floor,
    the SF-iDOBC weight norms and a warning per channel whose weights keep growing."""
    summary = paper_summary(analyses)
    weights = {exp: a["weights"] for exp, a in analyses.items() if a["weights"]}
    floors = {exp: a["no_wind_floor"] for exp, a in analyses.items() if a["no_wind_floor"]}
    lines = [header]
    for n, exp in enumerate(summary, start=1):
        axes = axes_of(exp)
        title = {"hover": "Table 1: hovering at [1, -1, 2]", "square": "Table 2: square trajectory"}[exp]
        lines += ["", f"{title}  (IAE, mean +- std over seeds)", f"{'Controller':<26}" +
                  "".join(f"{a:>18}" for a in axes)]
        for kind, s in summary[exp].items():
            lines.append(f"{kind:<26}" + "".join(f"{s['iae_mean'][a]:>10.3f} +-{s['iae_std'][a]:>6.3f}"
                                                 if math.isfinite(s['iae_std'][a]) else
                                                 f"{s['iae_mean'][a]:>10.3f} (1 seed)" for a in axes))
        if ControllerKind.SF_DOBC in summary[exp] and ControllerKind.SF_IDOBC in summary[exp]:
            d, i = summary[exp]["SF-DOBC"]["iae_mean"], summary[exp]["SF-iDOBC"]["iae_mean"]
            lines.append(f"{'Reduction iDOBC/DOBC (%)':<26}" + "".join(f"{reduction_pct(d[a], i[a]):>18.1f}" for a in axes))
        if ControllerKind.SF in summary[exp] and ControllerKind.SF_DOBC in summary[exp]:
            s, d = summary[exp]["SF"]["iae_mean"], summary[exp]["SF-DOBC"]["iae_mean"]
            lines.append(f"{'Reduction DOBC/SF (%)':<26}" + "".join(f"{reduction_pct(s[a], d[a]):>18.1f}" for a in axes))
        if exp in floors:
            lines.append(f"{'No-wind floor (all ctrl.)':<26}" + "".join(f"{floors[exp][a]:>18.3f}" for a in axes))
        p = PAPER[exp]
        for kind in ("SF-DOBC", "SF-iDOBC"):
            lines.append(f"{'Paper ' + kind:<26}" + "".join(f"{p[kind][a]:>18.3f}" for a in axes))
        lines.append(f"{'Paper reduction (%)':<26}" +
                     "".join(f"{reduction_pct(p['SF-DOBC'][a], p['SF-iDOBC'][a]):>18.1f}" for a in axes))
        if exp in weights:
            lines.append("SF-iDOBC weights ||Theta|| (final mean / max over seeds):  " + ",  ".join(
                f"{ch} {w['final_mean']:.3g} / {w['max']:.3g}" for ch, w in weights[exp].items()))
            for ch, w in weights[exp].items():
                if w["growing_seeds"]:
                    lines.append(f"WARNING: {exp}: SF-iDOBC weights of channel {ch} still growing at the end of the "
                                 f"flight (adaptation law not converging) on seeds {w['growing_seeds']}")
            if any(w["growing_seeds"] for w in weights[exp].values()):
                lines.append("  remedy: " + growth_remedy(analyses[exp].get("config", {}).get("adaptation", "paper")))
    return "\n".join(lines)
