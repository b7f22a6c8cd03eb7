"""Numbers behind docs/adaptation.md: discrete-time stability of Eq. (36), the 120 s yaw check, and the IAE
table of SF-DOBC vs SF-iDOBC with the paper law and each robust law.

Run:
  python benchmarks/adaptation.py stability
  python benchmarks/adaptation.py yaw [--duration-s 120] [--seed 1]
  python benchmarks/adaptation.py table [--seeds 1-5] [--jobs 2] [--out table.jsonl]   (resumable)
  python benchmarks/adaptation.py format table.jsonl         # the markdown tables of docs/adaptation.md
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from mission.experiments import axes_of, extended, parse_seeds
from mission.inprocess import fly, start_state, train_centres, wire_measurement, with_turbulence
from mission.metrics import iae_per_axis
from offboard_ctrl import rbf
from offboard_ctrl.actuators import normalized_controls
from offboard_ctrl.config import load_controller_config
from offboard_ctrl.controllers import FeedbackLinearizingController, Reference
from offboard_ctrl.kinds import ControllerKind
from vehicle_interface.mission_files import resolve_mission
from sitl_plant.config import load_plant_config
from sitl_plant.plant import PlantSim
from sitl_plant.telemetry import fields_from_sensors
from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.vehicle import load_vehicle

LAWS = ("paper", "sigma", "emod", "projection", "deadzone")
CASES = (("hover", None), ("hover", 300.0), ("square", None))


def _configs():
    plant = load_plant_config()
    return plant, load_vehicle(plant.vehicle), load_controller_config(), load_vehicle()


# -- stability ------------------------------------------------------------------------------------------------
def cmd_stability(args):
    cfg = load_controller_config()
    lam = cfg.rbf.lambda_xyz
    h = 0.002
    print(f"Explicit Euler of Eq. (36) at the control step, S frozen: g = h lambda ||S||^2 (lambda = {lam:g}, "
          f"h = {h * 1e3:g} ms: g = {h * lam:g} ||S||^2)")
    rows = (("x, y, z", cfg.gains.k_xyz, cfg.rbf.q_diag_xyz), ("psi", cfg.gains.k_psi, cfg.rbf.q_diag_psi))
    for name, k, q in rows:
        p = rbf.lyapunov_p(k, q)
        print(f"\nchannel {name}: K = {list(k)}, Q = diag{list(q)}, P B = {np.round(p[:, -1], 5).tolist()}, "
              f"B^T P B = {p[-1, -1]:.5f}")
        gc = rbf.critical_step_gain(k, q)
        print(f"  closed form g_crit = q_n / (2 (B^T P B)^2) = {gc:.4f}")
        for hh in (0.001, 0.002, 0.01):
            ge = rbf.discrete_critical_gain(k, q, hh)
            print(f"  exact discrete loop, h = {hh * 1e3:4g} ms: g_crit = {ge:.4f}  (||S||^2 = {ge / (hh * lam):.4f} "
                  f"at lambda {lam:g})")
        print("  spectral radius of the loop vs ||S||^2 (h = 2 ms, lambda = 1000):")
        for s2 in (0.1, 0.25, 0.5, 1.0, 1.001, 1.5, 2.0, 4.86, 5.0):
            r = rbf.spectral_radius(rbf.adaptive_loop_matrix(k, q, h, h * lam * s2))
            print(f"    ||S||^2 = {s2:6.3f}  g = {h * lam * s2:6.3f}  rho = {r:.6f}  "
                  f"({'unstable' if r > 1 else 'stable'}; per second x{r ** 500:.3g})")
        kappa = cfg.rbf.step_normalization
        g5 = h * lam * 5
        ge = g5 / (1 + kappa * g5 / gc)
        print(f"  robust laws, step_normalization {kappa:g}: at ||S||^2 = 5, g_eff = {ge:.4f} (< g_crit/{kappa:g} = "
              f"{gc / kappa:.4f}), rho = {rbf.spectral_radius(rbf.adaptive_loop_matrix(k, q, h, ge)):.6f}")


# -- yaw ------------------------------------------------------------------------------------------------------
def cmd_yaw(args):
    plant_cfg, veh, cfg, cveh = _configs()
    plant_cfg = with_turbulence(plant_cfg, args.wind, args.coupling)
    plan = extended(resolve_mission("hover"), args.duration_s)
    cen = train_centres(plant_cfg, veh, cfg, cveh, plan, args.seed)
    print(f"hover {args.duration_s:g} s, coupling {plant_cfg.coupling}, wind {args.wind}, seed {args.seed}")
    print(f"psi centres (k-means on the SF training flight's e_psi): max |mu| = "
          f"{np.abs(cen.centres['psi']).max():.3g}, widths = {cen.widths['psi']}")
    dobc = fly(plant_cfg, veh, cfg, cveh, "SF-DOBC", plan, args.seed)
    print(f"SF-DOBC   IAE psi = {iae_per_axis(dobc.log, plan)['psi']:.7f}")
    plant = PlantSim(plant_cfg, veh, start_state(plan), args.seed)
    ctrl = FeedbackLinearizingController(cfg, cveh, "SF-iDOBC", cen, plant_cfg.frame_rate_hz)
    gc = rbf.discrete_critical_gain(cfg.gains.k_psi, cfg.rbf.q_diag_psi, 1.0 / plant_cfg.frame_rate_hz)
    rows, logs = [], []
    from sitl_plant.groundtruth import COLUMNS, groundtruth_row
    for _ in range(int(round(args.duration_s * plant_cfg.frame_rate_hz))):
        meas = wire_measurement(fields_from_sensors(plant.sensors()))
        sp = ctrl.step(meas, Reference(*plan.reference_at(plant.time_s)))
        c = normalized_controls(sp.thrust_n, sp.torque_nm, cveh)
        plant.apply_setpoint(ActuatorSetpoint.from_controls(c))
        logs.append(groundtruth_row(plant))
        ch = ctrl.channels["psi"]
        s = rbf.activation(ch.e, cen.centres["psi"], cen.widths["psi"], cfg.rbf.activation)
        rows.append((plant.time_s, abs(ch.e[0]), abs(ch.e[1]), math.hypot(*ch.theta), sum(x * x for x in s),
                     abs(ch.v_nn)))
        plant.step_frame()
    logs.append(groundtruth_row(plant))
    arr = np.array(logs)
    iae = iae_per_axis({n: arr[:, i] for i, n in enumerate(COLUMNS)}, plan)
    a = np.array(rows)
    print(f"SF-iDOBC  IAE psi = {iae['psi']:.7f}   (pi/2 = {math.pi / 2:.7f}; the 500 Hz ZOH chain gives 1.5700109)")
    g = a[:, 4] * cfg.rbf.lambda_psi / plant_cfg.frame_rate_hz
    print(f"g = h lambda ||S||^2 over the flight: median {np.median(g):.2f}, min {g.min():.2f}, max {g.max():.2f}; "
          f"fraction of steps above g_crit = {gc:.3f}: {np.mean(g > gc):.3f}")
    print(f"{'t s':>6} {'|e_psi| max':>12} {'|e_psi_dot| max':>16} {'||Theta||':>11} {'||S||^2 mean':>13} "
          f"{'|v_nn| max':>11}   (each over the preceding second)")
    for t in args.times:
        if t > args.duration_s:
            break
        j = int(t * plant_cfg.frame_rate_hz) - 1
        w = a[max(0, j - int(plant_cfg.frame_rate_hz)):j + 1]
        print(f"{t:6g} {w[:, 1].max():12.3e} {w[:, 2].max():16.3e} {w[-1, 3]:11.3e} {w[:, 4].mean():13.3f} "
              f"{w[:, 5].max():11.3e}")


# -- table ----------------------------------------------------------------------------------------------------
NEGLIGIBLE = 1e-3     # a weight norm this small does nothing (|v_nn| <= ||Theta|| ||S||): not reported as drift


def settled(norm: np.ndarray) -> bool:
    """Mean ||Theta|| over the last sixth within 25 % of the mean over the second sixth, or negligible."""
    n = len(norm) // 6
    return bool(norm[-n:].mean() < 1.25 * norm[n:2 * n].mean() or norm.max() < NEGLIGIBLE) if n else True


def run_case(task):
    coupling, experiment, duration_s, seed, (plant_cfg, veh, cfg, cveh) = task
    plant_cfg = with_turbulence(plant_cfg, "light", coupling)
    plan = extended(resolve_mission(experiment), duration_s)
    t0 = time.monotonic()
    cen = train_centres(plant_cfg, veh, cfg, cveh, plan, seed)
    axes = axes_of(experiment)
    out = {"coupling": coupling, "experiment": experiment, "duration_s": plan.duration_s, "seed": seed,
           "iae": {}, "weights": {}}
    f = fly(plant_cfg, veh, cfg, cveh, "SF-DOBC", plan, seed)
    out["iae"]["SF-DOBC"] = {a: v for a, v in iae_per_axis(f.log, plan).items() if a in axes}
    for law in LAWS:
        lcfg = replace(cfg, rbf=replace(cfg.rbf, adaptation=law))
        f = fly(plant_cfg, veh, lcfg, cveh, "SF-iDOBC", plan, seed, centres=cen)
        out["iae"][law] = {a: v for a, v in iae_per_axis(f.log, plan).items() if a in axes}
        out["weights"][law] = {ch: {"final": float(m[-1]), "max": float(m.max()), "settled": settled(m)}
                               for ch, m in f.monitor.items()}
    out["wall_s"] = time.monotonic() - t0
    return out


def _key(r):
    return (r["coupling"], r["experiment"], r["duration_s"], r["seed"])


def cmd_table(args):
    """One JSON line per (coupling, experiment, seed) appended to --out as it finishes; a rerun skips those done.
    The configs are read once here and shipped to the workers (a file edited mid-run cannot mix versions)."""
    configs = _configs()
    done = []
    try:
        with open(args.out) as fh:
            done = [json.loads(line) for line in fh if line.strip()]
    except FileNotFoundError:
        pass
    have = {_key(r) for r in done}
    tasks = [(c, e, d, s, configs) for c in ("force", "matched") for e, d in CASES for s in args.seeds
             if (c, e, extended(resolve_mission(e), d).duration_s, s) not in have]
    t0 = time.monotonic()
    results = list(done)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool, open(args.out, "a") as fh:
        for r in pool.map(run_case, tasks):
            results.append(r)
            fh.write(json.dumps(r) + "\n")
            fh.flush()
            print(f"[{time.monotonic() - t0:7.1f} s] {r['coupling']} {r['experiment']} {r['duration_s']:g} s seed "
                  f"{r['seed']} ({r['wall_s']:.0f} s)", file=sys.stderr, flush=True)
    print(format_table(results))


def format_table(results) -> str:
    lines = []
    keys = sorted({(r["coupling"], r["experiment"], r["duration_s"]) for r in results},
                  key=lambda k: (k[0], k[1] != "hover", k[2]))
    for coupling, exp, dur in keys:
        rs = [r for r in results if (r["coupling"], r["experiment"], r["duration_s"]) == (coupling, exp, dur)]
        axes = axes_of(exp)
        seeds = [r["seed"] for r in rs]
        lines += ["", f"**{exp} {dur:g} s, coupling {coupling}, wind light, seeds {min(seeds)}-{max(seeds)} "
                  f"({len(seeds)})**: IAE mean (std) and, for SF-iDOBC, % vs SF-DOBC (negative: better)", "",
                  "| controller | " + " | ".join(axes) + " | max ‖Theta‖ (x,y,z) | drifting (ch:seeds) |",
                  "|---|" + "---|" * (len(axes) + 2)]
        base = {a: np.mean([r["iae"]["SF-DOBC"][a] for r in rs]) for a in axes}
        for kind in ("SF-DOBC",) + LAWS:
            vals = {a: np.array([r["iae"][kind][a] for r in rs]) for a in axes}
            cells = []
            for a in axes:
                m, s = vals[a].mean(), vals[a].std()
                cell = f"{m:.3f} ({s:.3f})"
                if kind != ControllerKind.SF_DOBC:
                    cell += f" {100 * (m - base[a]) / base[a]:+.1f} %"
                cells.append(cell)
            if kind == ControllerKind.SF_DOBC:
                wmax, drift = "", ""
            else:
                wmax = f"{max(r['weights'][kind][ch]['max'] for r in rs for ch in 'xyz'):.3g}"
                d = {ch: [r["seed"] for r in rs if not r["weights"][kind][ch]["settled"]
                          and r["weights"][kind][ch]["max"] >= NEGLIGIBLE] for ch in ("x", "y", "z", "psi")}
                drift = ", ".join(f"{ch}:{''.join(map(str, v)) if len(v) < len(rs) else 'all'}"
                                  for ch, v in d.items() if v) or "none"
            name = kind if kind == ControllerKind.SF_DOBC else f"SF-iDOBC {kind}"
            lines.append(f"| {name} | " + " | ".join(cells) + f" | {wmax} | {drift} |")
    return "\n".join(lines)


def cmd_format(args):
    with open(args.path) as fh:
        print(format_table([json.loads(line) for line in fh if line.strip()]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("stability").set_defaults(func=cmd_stability)
    y = sub.add_parser("yaw")
    y.add_argument("--duration-s", type=float, default=120.0)
    y.add_argument("--seed", type=int, default=1)
    y.add_argument("--wind", default="light")
    y.add_argument("--coupling", default=None)
    y.add_argument("--times", type=float, nargs="+", default=[1, 2, 5, 10, 30, 60, 90, 100, 110, 120, 300],
                   help="report the preceding second at these times")
    y.set_defaults(func=cmd_yaw)
    t = sub.add_parser("table")
    t.add_argument("--seeds", type=parse_seeds, default=list(range(1, 6)))
    t.add_argument("--jobs", type=int, default=2)
    t.add_argument("--out", default="adaptation_table.jsonl")
    t.set_defaults(func=cmd_table)
    f = sub.add_parser("format")
    f.add_argument("path")
    f.set_defaults(func=cmd_format)
    args = ap.parse_args(argv)
    args.func(args)


if __name__ == "__main__":
    main()
