"""Reference-flight fingerprints: a SHA-256 of every logged number of short in-process flights.

Every controller, both couplings, both fidelities, every adaptation law and both activations, plus the batched
engine's IAE for a few seeds. A refactoring that claims "no behaviour change" must print the same lines before
and after on the same machine (numpy/scipy versions change the last bits, so the hashes are not committed).
Run: python benchmarks/reference_flights.py [--duration-s 6] > before.txt, change, rerun, diff.
"""
from __future__ import annotations

import argparse
import hashlib
from dataclasses import replace

import numpy as np

from mission.batch import Member, fly_batch
from mission.experiments import load_configs
from mission.inprocess import fly, train_centres
from offboard_ctrl.kinds import ControllerKind
from vehicle_interface.mission_files import resolve_mission


def digest(flight) -> str:
    h = hashlib.sha256()
    for name in sorted(flight.log):
        h.update(name.encode())
        h.update(np.ascontiguousarray(flight.log[name], dtype=np.float64).tobytes())
    for group in (flight.errors, flight.monitor):
        for ch in sorted(group):
            h.update(ch.encode())
            h.update(np.ascontiguousarray(group[ch], dtype=np.float64).tobytes())
    h.update(f"{flight.held_steps},{flight.guarded_steps}".encode())
    return h.hexdigest()[:16]


def cases():
    for fidelity in ("paper", "rigid_body"):
        for coupling in (("force", "matched") if fidelity == "paper" else ("force",)):
            for mission in ("hover", "square"):
                for kind in ControllerKind:
                    yield fidelity, coupling, mission, kind, "paper", "paper"
            if fidelity == "paper":
                for law in ("sigma", "emod", "projection", "deadzone"):
                    yield fidelity, coupling, "hover", "SF-iDOBC", law, "paper"
                yield fidelity, coupling, "hover", "SF-iDOBC", "paper", "gaussian"


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration-s", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    plant0, vehicle, ctrl0, ctrl_vehicle = load_configs()
    for fidelity, coupling, mission, kind, law, act in cases():
        plant_cfg = replace(plant0.with_wind("light"), fidelity=fidelity, coupling=coupling)
        ctrl_cfg = replace(ctrl0, rbf=replace(ctrl0.rbf, adaptation=law, activation=act))
        plan = resolve_mission(mission)
        centres = None
        if kind == ControllerKind.SF_IDOBC:
            centres = train_centres(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, plan, args.seed)
        flight = fly(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, kind, plan, args.seed, centres=centres,
                     record_errors=True, duration_s=args.duration_s)
        print(f"{fidelity:<10} {coupling:<7} {mission:<6} {kind:<8} {law:<10} {act:<8} {digest(flight)}")
    plant_cfg = plant0.with_wind("light")
    plan = resolve_mission("square")
    for kind in ControllerKind:
        members = []
        for seed in (1, 2, 3):
            centres = (train_centres(plant_cfg, vehicle, ctrl0, ctrl_vehicle, plan, seed)
                       if kind == ControllerKind.SF_IDOBC else None)
            members.append(Member(kind=kind, seed=seed, centres=centres))
        out = fly_batch(plant_cfg, vehicle, ctrl0, ctrl_vehicle, members, plan, duration_s=args.duration_s)
        print(f"batch      force   square {kind:<8} " + " ".join(f"{v!r}" for r in out.iae for v in r.values()))


if __name__ == "__main__":
    main()
