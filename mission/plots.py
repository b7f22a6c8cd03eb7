"""Figures from flight logs (`sitl-mission plot`) and from comparisons (`compare --boxplot`, the report).

    sitl-mission plot LOG_DIR... [--labels A,B] [--out DIR] [--mission NAME|FILE] [--dpi 110]

Each LOG_DIR holds groundtruth.csv and optionally controller.csv (mission.logs: in-process logs of
`compare --log-dir` and the two processes' logs alike). The mission, for the reference, comes from --mission,
else from the first log directory that stores one (mission.yaml, or a packaged mission named in flight.json
or the controller's summary.json); without one the reference is left out. Files written to --out:
    wind.png           wind force on the vehicle, x, y, z in newtons vs time (the paper's Fig. 5); one line
                       per distinct wind realisation among the logs
    trajectory_3d.png  3-D path with the reference (Figs. 6, 8, 9)
    position.png       x, y, z in metres vs time with the reference (Fig. 7)
    heading.png        psi in radians vs time with the reference
    weights.png        SF-iDOBC ||Theta|| per channel vs time (only when a log carries weight norms)
Everything is drawn in the paper's frame (x north, y west, z up; psi counter-clockwise), the frame the
missions are written in. matplotlib is an optional extra (pip install 'sfidobc-sitl[plot]'); it is imported
inside the functions, figures are matplotlib.figure.Figure objects rendered by the Agg canvas (no pyplot,
no display needed).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offboard_ctrl.controllers import CHANNELS
from vehicle_interface.mission_files import resolve_mission
from vehicle_interface.waypoints import MissionError, MissionPlan

from .logs import LogError, read_controller, read_groundtruth, read_meta, read_mission, theta_norms

AXIS_UNITS = {"x": "m", "y": "m", "z": "m", "psi": "rad"}


class PlotError(RuntimeError):
    """matplotlib missing, or nothing to draw."""


def _figure(**kw):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise PlotError("plots need matplotlib, an optional extra: pip install 'sfidobc-sitl[plot]' "
                        "(or pip install matplotlib)") from None
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def save(fig, path, dpi: int = 110) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


# ---------------------------------------------------------------------------------------------------------
# Flight data in the paper's frame
# ---------------------------------------------------------------------------------------------------------

@dataclass
class FlightData:
    label: str
    log: dict                  # ground-truth columns (NED, as logged)
    controller: dict | None    # controller.csv columns
    plan: MissionPlan | None
    meta: dict

    @property
    def t(self):
        return self.log["time_s"]

    def pos_zup(self):
        return self.log["pos_n_m"], -self.log["pos_e_m"], -self.log["pos_d_m"]

    def psi(self):
        return np.unwrap(-self.log["yaw_rad"])

    def wind_zup(self):
        return self.log["wind_force_n_n"], -self.log["wind_force_e_n"], -self.log["wind_force_d_n"]


def load_flight(directory, label: str | None = None) -> FlightData:
    meta = read_meta(directory)
    return FlightData(label or meta.get("controller") or Path(directory).name, read_groundtruth(directory),
                      read_controller(directory), read_mission(directory), meta)


def default_labels(dirs) -> list:
    """The controller names from the logs; with the seed added where names repeat; else directory names."""
    metas = [read_meta(d) for d in dirs]
    names = [m.get("controller") or Path(d).name for m, d in zip(metas, dirs)]
    if len(set(names)) < len(names):
        names = [f"{n} seed {m['seed']}" if "seed" in m else f"{n} ({Path(d).name})"
                 for n, m, d in zip(names, metas, dirs)]
    return names


def reference_series(plan: MissionPlan, t):
    """Reference x, y, z, psi at each time (step-wise, as the controller samples it)."""
    refs = [plan.reference_at(float(tk)) for tk in t]
    pos = np.array([r[0] for r in refs], float).reshape(-1, 3)
    return pos[:, 0], pos[:, 1], pos[:, 2], np.array([r[1] for r in refs], float)


def _title(flights, what: str) -> str:
    plan = next((f.plan for f in flights if f.plan is not None), None)
    seeds = sorted({f.meta.get("seed") for f in flights if f.meta.get("seed") is not None})
    s = f"{what}: mission {plan.name}" if plan else what
    if seeds:
        s += f", seed {', '.join(map(str, seeds))}"
    return s


# ---------------------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------------------

def figure_wind(flights):
    """Fig. 5: wind force x, y, z (N) vs time (s), one line per distinct realisation."""
    fig = _figure(figsize=(8, 6.5), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    shown = []
    for f in flights:
        w = np.column_stack(f.wind_zup())
        if any(len(w) == len(s) and np.array_equal(w, s) for s in shown):
            continue
        shown.append(w)
        same = [g.label for g in flights if np.array_equal(np.column_stack(g.wind_zup()), w)]
        for i, ax in enumerate(axs):
            ax.plot(f.t, w[:, i], lw=0.9, label=", ".join(same))
    for ax, name in zip(axs, ("x (north)", "y (west)", "z (up)")):
        ax.set_ylabel(f"F_{name[0]} (N)")
        ax.set_title(f"wind force along {name}", fontsize=9, loc="left")
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time (s)")
    if len(shown) > 1 or len(flights) > 1:
        axs[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(_title(flights, "Wind disturbance force (z-up frame)"))
    return fig


def figure_position(flights, plan: MissionPlan | None):
    """Fig. 7: x, y, z (m) vs time (s) with the reference."""
    fig = _figure(figsize=(8, 7), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    if plan is not None:
        t = max((f.t for f in flights), key=len)
        ref = reference_series(plan, t)
        for i, ax in enumerate(axs):
            ax.step(t, ref[i], where="post", color="k", ls="--", lw=1.0, label="reference")
    for f in flights:
        for ax, q in zip(axs, f.pos_zup()):
            ax.plot(f.t, q, lw=1.0, label=f.label)
    for ax, a in zip(axs, "xyz"):
        ax.set_ylabel(f"{a} (m)")
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time (s)")
    axs[0].legend(fontsize=8, loc="best")
    fig.suptitle(_title(flights, "Position (x north, y west, z up)"))
    return fig


def figure_heading(flights, plan: MissionPlan | None):
    """Heading psi (rad) vs time (s) with the reference."""
    fig = _figure(figsize=(8, 3.8), layout="constrained")
    ax = fig.subplots()
    if plan is not None:
        t = max((f.t for f in flights), key=len)
        ax.step(t, reference_series(plan, t)[3], where="post", color="k", ls="--", lw=1.0, label="reference")
    for f in flights:
        ax.plot(f.t, f.psi(), lw=1.0, label=f.label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("psi (rad)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.suptitle(_title(flights, "Heading psi (counter-clockwise from north)"))
    return fig


def figure_trajectory_3d(flights, plan: MissionPlan | None):
    """Figs. 6, 8, 9: the 3-D path with the reference (waypoints joined in order)."""
    fig = _figure(figsize=(7.5, 6.5), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    if plan is not None:
        pts = np.array([plan.start_pos_m] + [w.pos_m for w in plan.waypoints], float)
        ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], "k--", lw=1.0, marker="o", ms=3, label="reference")
    for f in flights:
        x, y, z = f.pos_zup()
        ax.plot(x, y, z, lw=1.0, label=f.label)
    ax.set_xlabel("x north (m)")
    ax.set_ylabel("y west (m)")
    ax.set_zlabel("z up (m)")
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(_title(flights, "Trajectory"), fontsize=10)
    return fig


def figure_weights(flights):
    """||Theta|| per channel vs time for the flights whose controller log carries weight norms (or None)."""
    series = [(f.label, theta_norms(f.controller)) for f in flights]
    series = [(lab, s) for lab, s in series if s]
    if not series:
        return None
    chans = [ch for ch in CHANNELS if any(ch in s for _, s in series)]
    fig = _figure(figsize=(8, 1.9 * len(chans) + 1.0), layout="constrained")
    axs = np.atleast_1d(fig.subplots(len(chans), 1, sharex=True))
    for ax, ch in zip(axs, chans):
        for lab, s in series:
            if ch in s:
                ax.plot(s[ch][0], s[ch][1], lw=1.0, label=lab)
        ax.set_ylabel(f"||Theta_{ch}|| ({'rad/s^2' if ch == 'psi' else 'm/s^4'})")   # v_nn = Theta^T S, S unitless
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time (s)")
    axs[0].legend(fontsize=8, loc="best")
    fig.suptitle(_title(flights, "SF-iDOBC RBF weight norms per channel"))
    return fig


def figure_boxplot(analysis: dict, title: str | None = None):
    """IAE per controller, one panel per axis (a `compare` result: its iae[ctrl][axis]['per_seed'])."""
    axes, ctrls = analysis["axes"], analysis["controllers"]
    fig = _figure(figsize=(3.0 * len(axes) + 1.0, 4.2), layout="constrained")
    panels = np.atleast_1d(fig.subplots(1, len(axes)))
    for ax, a in zip(panels, axes):
        data = [np.asarray(analysis["iae"][c][a]["per_seed"], float) for c in ctrls]
        ax.boxplot(data, showmeans=True)
        ax.set_xticks(range(1, len(ctrls) + 1), ctrls, rotation=20, fontsize=8)
        floor = analysis.get("no_wind_floor", {}).get(a)
        if floor is not None:
            ax.axhline(floor, color="0.5", ls=":", lw=1.0, label="no-wind floor (SF)")
            if ax is panels[0]:
                ax.legend(fontsize=7, loc="best")
        ax.set_title(a)
        ax.set_ylabel(f"IAE {a} ({AXIS_UNITS[a]} s)")
        ax.grid(True, axis="y", alpha=0.3)
    fig.supxlabel("box: quartiles and median; triangle: mean; whiskers: 1.5 x IQR; circles: outliers", fontsize=8)
    cfg = analysis.get("config", {})
    n = len(analysis.get("seeds", []))
    fig.suptitle(title or f"IAE over {n} seeds: mission {analysis.get('mission', '?')}, coupling "
                          f"{cfg.get('coupling')}, fidelity {cfg.get('fidelity')}, wind {cfg.get('wind')}")
    return fig


def boxplot(analysis: dict, path, title: str | None = None, dpi: int = 110) -> Path:
    return save(figure_boxplot(analysis, title), path, dpi)


def plot_flights(dirs, out_dir, labels=None, mission: MissionPlan | None = None, dpi: int = 110,
                 prefix: str = "") -> list:
    """Write the flight figures for log directories `dirs` into `out_dir`; returns the paths written."""
    dirs = [Path(d) for d in dirs]
    if not dirs:
        raise PlotError("no log directories")
    labels = list(labels) if labels else default_labels(dirs)
    if len(labels) != len(dirs):
        raise PlotError(f"{len(labels)} labels for {len(dirs)} log directories")
    flights = [load_flight(d, lab) for d, lab in zip(dirs, labels)]
    plan = mission or next((f.plan for f in flights if f.plan is not None), None)
    for f in flights:
        f.plan = plan if f.plan is None else f.plan
    out = Path(out_dir)
    written = [save(figure_wind(flights), out / f"{prefix}wind.png", dpi),
               save(figure_trajectory_3d(flights, plan), out / f"{prefix}trajectory_3d.png", dpi),
               save(figure_position(flights, plan), out / f"{prefix}position.png", dpi),
               save(figure_heading(flights, plan), out / f"{prefix}heading.png", dpi)]
    wf = figure_weights(flights)
    if wf is not None:
        written.append(save(wf, out / f"{prefix}weights.png", dpi))
    return written


# ---------------------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------------------

def add_parser(sub):
    p = sub.add_parser("plot", help="figures from flight logs (wind, trajectory, position, heading, weights)",
                       description=__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log_dirs", nargs="+", metavar="LOG_DIR", help="directories with groundtruth.csv")
    p.add_argument("--labels", default=None, help="comma-separated legend labels, one per LOG_DIR "
                                                  "(default: the controller names in the logs)")
    p.add_argument("--out", default="plots", help="output directory (default ./plots)")
    p.add_argument("--mission", default=None, help="packaged mission name or file (default: the one in the logs)")
    p.add_argument("--dpi", type=int, default=110)
    p.set_defaults(func=cmd_plot)
    return p


def cmd_plot(args) -> int:
    try:
        plan = resolve_mission(args.mission) if args.mission else None
        labels = [s.strip() for s in args.labels.split(",")] if args.labels else None
        paths = plot_flights(args.log_dirs, args.out, labels, plan, args.dpi)
    except (PlotError, LogError, MissionError) as exc:
        print(f"sitl-mission plot: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0
