"""One flight of offboard-ctrl through a real autopilot (PX4 SIH, ArduCopter SITL), measured for the accelerometer
path (docs/real_autopilot.md, "Noisy IMUs on real autopilots"): IAE per axis against the mission's reference
(from the autopilot's own position estimate, mission frame, z-up), the largest commanded and measured body rate,
the exit; log-dir/trace.csv holds the flown positions.

    python benchmarks/autopilot_noise.py --accel-filter complementary --cutoff-hz 10 -- \
        --link px4 --connect udpin:127.0.0.1:14545 --mission leg.yaml --controller SF --log-dir DIR

Everything after `--` is offboard-ctrl's own arguments. The options before it replace the target's imu section
and (--jerk-tau-s, --l-d) the controller config's observer section, through temporary copies of both files.
Prints one JSON line.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
from pathlib import Path

import yaml

from offboard_ctrl import cli
from offboard_ctrl.config import default_path
from offboard_ctrl.measurement import to_paper_frame
from offboard_ctrl.targets import load_target


def temp_files(ns, ctrl_args, tmp: Path) -> list:
    """offboard-ctrl's arguments with --target / --config pointing at the edited copies."""
    args = cli.build_parser().parse_args(ctrl_args)
    target_src = args.target or cli.DEFAULT_TARGET[args.link]
    target = load_target(target_src)
    data = yaml.safe_load(Path(target.source).read_text())
    data["vehicle"] = target.config.vehicle
    data["imu"] = {"accel_filter": ns.accel_filter, "accel_cutoff_hz": ns.cutoff_hz,
                   "accel_filter_order": ns.order}
    (tmp / "target.yaml").write_text(yaml.safe_dump(data))
    extra = ["--target", str(tmp / "target.yaml")]
    if ns.jerk_tau_s is not None or ns.l_d is not None:
        cdata = yaml.safe_load(Path(args.config or default_path("controller.yaml")).read_text())
        if ns.jerk_tau_s is not None:
            cdata["observer"]["jerk_filter_time_constant_s"] = ns.jerk_tau_s
        if ns.l_d is not None:
            cdata["observer"]["l_d_xyz"] = cdata["observer"]["l_d_psi"] = ns.l_d
        (tmp / "controller.yaml").write_text(yaml.safe_dump(cdata))
        extra += ["--config", str(tmp / "controller.yaml")]
    return ctrl_args + extra


def fly(ctrl_args) -> dict:
    args = cli.build_parser().parse_args(ctrl_args)
    flight = cli.setup(args)
    link, plan = flight.link, flight.plan
    rows, rates, first = [], [], []
    poll, send = link.poll, link.send_setpoint

    def poll_rec(timeout_s):
        out = poll(timeout_s)
        if link.commanding:
            for m in out:
                st = to_paper_frame(m)
                rows.append((m.time_usec * 1e-6, st.pos_m, max(map(abs, m.omega_frd_rad_s))))
                if len(rows) == 1:
                    first.append((m.vel_ned_m_s, st.eta_rad))
        return out

    def send_rec(time_usec, thrust_n, torque):
        c = send(time_usec, thrust_n, torque)
        if math.isfinite(c[0]):
            rates.append(max(map(abs, c[:3])))
        return c
    raw, take = [], link._take_imu

    def take_rec(stamp_us, f_frd):                  # the unfiltered specific force over the hover (1..5 s)
        if link.commanding and 1.0 <= (stamp_us - link._t0_us) * 1e-6 <= 5.0:
            raw.append(f_frd)
        take(stamp_us, f_frd)
    link.poll, link.send_setpoint, link._take_imu = poll_rec, send_rec, take_rec
    code = cli.run_autopilot(flight)
    with open(Path(flight.log_dir) / "trace.csv", "w") as out:      # mission t, z-up position, max |omega|
        out.write("t_s,x_m,y_m,z_m,max_rate_rad_s\n")
        out.writelines(f"{t:.4f},{p[0]:.4f},{p[1]:.4f},{p[2]:.4f},{w:.4f}\n" for t, p, w in rows)
    iae = [0.0, 0.0, 0.0]
    for (t0, p, _), (t1, _, _) in zip(rows, rows[1:]):
        ref, _ = plan.reference_at(t0)
        for i in range(3):
            iae[i] += abs(p[i] - ref[i]) * (t1 - t0)
    return {"exit_code": code, "exit_reason": link.exit[1] if link.exit else "", "flown_s": round(rows[-1][0], 3) if rows else 0.0,
            "iae_xyz_m_s": [round(v, 4) for v in iae],
            "max_cmd_rate_deg_s": round(math.degrees(max(rates, default=0.0)), 1),
            "at_switch": {"vel_ned_m_s": [round(v, 3) for v in first[0][0]],
                          "euler_zup_deg": [round(math.degrees(a), 1) for a in first[0][1]]} if first else None,
            "max_meas_rate_deg_s": round(math.degrees(max((r[2] for r in rows), default=0.0)), 1),
            "hover_accel_std_frd_m_s2": [round(statistics.pstdev(a), 3) for a in zip(*raw)] if len(raw) > 1 else None}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                usage="autopilot_noise.py [options] -- OFFBOARD-CTRL-ARGS")
    p.add_argument("--accel-filter", choices=("off", "lowpass", "complementary"), default="off",
                   help="the target's imu.accel_filter (default: off)")
    p.add_argument("--cutoff-hz", type=float, default=10.0, help="imu.accel_cutoff_hz (default: 10)")
    p.add_argument("--order", type=int, default=2, help="imu.accel_filter_order (default: 2)")
    p.add_argument("--jerk-tau-s", type=float, default=None,
                   help="observer.jerk_filter_time_constant_s (default: the config's)")
    p.add_argument("--l-d", type=float, default=None, help="observer.l_d_xyz and l_d_psi (default: the config's)")
    cut = argv.index("--") if "--" in argv else len(argv)
    ns = p.parse_args(argv[:cut])              # --help prints the usage and exits 0 here
    if cut == len(argv):
        p.error("give the offboard-ctrl arguments after --")
    with tempfile.TemporaryDirectory() as tmp:
        result = fly(temp_files(ns, argv[cut + 1:], Path(tmp)))
    result.update(vars(ns), controller_args=" ".join(argv[cut + 1:]))
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
