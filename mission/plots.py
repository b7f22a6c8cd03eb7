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
    heading.png        psi in radians vs time with the reference (only when the mission commands a heading
                       change, or no mission is known; the axis spans at least HEADING_MIN_SPAN_RAD)
    inputs.png         thrust (N) and torques (N m, body FRD) the plant applied, saturated steps shaded
    observer.png       the observer's d_hat per axis x, y, z against the true disturbance seen the way the
                       observer sees it (only when a controller log carries d_hat: the controller process's)
    weights.png        SF-iDOBC ||Theta|| per channel vs time (only when a log carries weight norms)
Legends sit outside the axes (right of the panels), never over the data.
Everything is drawn in the paper's frame (x north, y west, z up; psi counter-clockwise), the frame the
missions are written in. matplotlib is an optional extra (pip install 'sfidobc-sitl[plot]'); it is imported
inside the functions, figures are matplotlib.figure.Figure objects rendered by the Agg canvas (no pyplot,
no display needed).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offboard_ctrl.config import load_controller_config
from offboard_ctrl.controllers import CHANNELS
from vehicle_interface.mission_files import resolve_mission
from vehicle_interface.waypoints import MissionError, MissionPlan
from sitl_plant.config import load_plant_config

from vehicle_interface.cli import RELATIVE_PATHS, HelpFormatter, flag_type
from vehicle_interface.yamlconfig import Count
from vehicle_interface.vehicle import load_vehicle

from .logs import LogError, read_controller, read_groundtruth, read_meta, read_mission, theta_norms

AXIS_UNITS = {"x": "m", "y": "m", "z": "m", "psi": "rad"}
HEADING_MIN_SPAN_RAD = 0.2      # a heading axis never zooms below this: float noise must not read as oscillation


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

    def has_d_hat(self) -> bool:
        return bool(self.controller) and all(f"{a}_d_hat" in self.controller for a in "xyz")


def load_flight(directory, label: str | None = None) -> FlightData:
    meta = read_meta(directory)
    return FlightData(label or meta.get("controller") or Path(directory).name, read_groundtruth(directory),
                      read_controller(directory), read_mission(directory), meta)


def commands_heading_change(plan: MissionPlan) -> bool:
    """True when the mission's start and waypoint headings are not all the same."""
    return len({plan.start_yaw_rad} | {w.yaw_rad for w in plan.waypoints}) > 1


def _legend_outside(fig, ax, **kw):
    """One legend for the figure, right of the panels (constrained layout makes room): never over the data."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    return fig.legend(handles, labels, loc="outside right center", fontsize=8, **kw)


def _lag(u, t, time_constant_s: float, y0: float | None = 0.0):
    """u through 1/(tau s + 1), discretised exactly for a zero-order hold on the log's time grid, started at y0
    (None: at u[0], as if u had always been u[0])."""
    y = np.empty_like(u)
    y[0] = u[0] if y0 is None else y0
    a = 1.0 - np.exp(-np.diff(t) / time_constant_s)
    for k in range(1, len(u)):
        y[k] = y[k - 1] + a[k - 1] * (u[k] - y[k - 1])
    return y


def observed_disturbance(flight: FlightData, observer, mass_kg: float, leak_rad_s: float) -> tuple:
    """(d per axis x, y, z as the observer sees it, a label) from the ground truth's wind force F (z-up).

    The observer estimates the matched-equivalent disturbance d of q^(4) = v + d (README "How w is built"):
    matched coupling d = F/m, its z high-passed by the plant's thrust leak s^2/(s + leak_rad_s)^2 (README,
    "Matched coupling is realised through the inputs"); force coupling F/m enters the acceleration, so
    d = (F/m)" (second derivative),
    seen through the jerk row's dirty-derivative lag 1/(tau s + 1). Either way d_hat follows d through
    L_d / (s + L_d) (the observer's error dynamics), so the true d is passed through the same lags, started
    where the flight starts them: the observer at d_hat = 0, the plant's leak at rest."""
    t = np.asarray(flight.t, float)
    f_m = [np.asarray(c, float) / mass_kg for c in flight.wind_zup()]
    inv_ld = 1.0 / observer.l_d_xyz
    if flight.meta.get("coupling") == "matched":
        for _ in range(2):                     # s/(s + a) = 1 - a/(s + a), twice
            f_m[2] = f_m[2] - _lag(f_m[2], t, 1.0 / leak_rad_s)
        return [_lag(a, t, inv_ld) for a in f_m], "F/m (z: the thrust leak's high-pass) through L_d/(s+L_d)"
    out = []
    for a in f_m:
        y = _lag(a, t, observer.jerk_filter_time_constant_s, None)
        out.append(_lag(np.gradient(np.gradient(y, t), t), t, inv_ld))
    return out, "d2(F/m)/dt2 through the jerk filter and L_d/(s+L_d)"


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
        _legend_outside(fig, axs[0])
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
    _legend_outside(fig, axs[0])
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
    ax.ticklabel_format(axis="y", useOffset=False)
    lo, hi = ax.get_ylim()
    if hi - lo < HEADING_MIN_SPAN_RAD:          # a still heading: show it still, not its float noise
        mid = 0.5 * (lo + hi)
        ax.set_ylim(mid - HEADING_MIN_SPAN_RAD / 2, mid + HEADING_MIN_SPAN_RAD / 2)
    _legend_outside(fig, ax)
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
    _legend_outside(fig, ax)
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
    _legend_outside(fig, axs[0])
    fig.suptitle(_title(flights, "SF-iDOBC RBF weight norms per channel"))
    return fig


def figure_observer(flights):
    """d_hat per axis x, y, z (m/s^4) against the true disturbance as the observer sees it (or None without
    d_hat in any controller log). The yaw channel has no disturbance and is left out."""
    flights = [f for f in flights if f.has_d_hat()]
    if not flights:
        return None
    observer, mass_kg = load_controller_config().observer, load_vehicle().mass_kg
    leak_rad_s = load_plant_config().wind.matched_thrust_leak_rad_s
    fig = _figure(figsize=(9, 7), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    labels = set()
    for f in flights:
        truth, what = observed_disturbance(f, observer, mass_kg, leak_rad_s)
        labels.add(what)
        for ax, a, d in zip(axs, "xyz", truth):
            line, = ax.plot(f.t, d, lw=0.9, ls="--", label=f"{f.label}: true d ({f.meta.get('coupling', '?')})")
            ax.plot(f.controller["time_s"], f.controller[f"{a}_d_hat"], lw=0.9, color=line.get_color(),
                    alpha=0.8, label=f"{f.label}: d_hat")
    for ax, a in zip(axs, "xyz"):
        ax.set_ylabel(f"d_{a} (m/s^4)")
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time (s); true d = " + "; ".join(sorted(labels)) + f", m = {mass_kg:g} kg, "
                       f"L_d = {observer.l_d_xyz:g}")
    _legend_outside(fig, axs[0])
    fig.suptitle(_title(flights, "Observer estimate d_hat against the true matched-equivalent disturbance"))
    return fig


def _spans(mask):
    """(start, stop) index pairs of the runs of True in mask (stop exclusive)."""
    m = np.concatenate(([False], np.asarray(mask, bool), [False])).astype(int)
    edges = np.flatnonzero(np.diff(m))
    return list(zip(edges[::2], edges[1::2]))


def figure_inputs(flights):
    """Thrust (N) and torques (N m, body FRD) the plant applied, with the steps it saturated shaded."""
    vehicle = load_vehicle()
    names = (("thrust_n", "thrust (N)", vehicle.max_thrust_n),
             ("torque_roll_nm", "roll torque (N m)", vehicle.max_torque_nm.roll),
             ("torque_pitch_nm", "pitch torque (N m)", vehicle.max_torque_nm.pitch),
             ("torque_yaw_nm", "yaw torque (N m)", vehicle.max_torque_nm.yaw))
    fig = _figure(figsize=(9, 8), layout="constrained")
    axs = fig.subplots(4, 1, sharex=True)
    first_span = True
    for f in flights:
        t = np.asarray(f.t, float)
        for ax, (col, _, _) in zip(axs, names):
            ax.plot(t, f.log[col], lw=0.9, label=f.label)
        for i, j in _spans(np.asarray(f.log["saturated"], float) != 0.0):
            for ax in axs:
                ax.axvspan(t[i], t[min(j, len(t) - 1)], color="tab:red", alpha=0.15, lw=0,
                           label="saturated (clipped)" if first_span and ax is axs[0] else None)
            first_span = False
    for ax, (_, label, limit) in zip(axs, names):
        ax.set_ylabel(label, fontsize=9)
        ax.axhline(limit, color="0.4", ls=":", lw=0.8, label="limit (vehicle file)" if ax is axs[0] else None)
        if ax is not axs[0]:
            ax.axhline(-limit, color="0.4", ls=":", lw=0.8)
        ax.grid(True, alpha=0.3)
    axs[-1].set_xlabel("time (s); shaded: steps the plant flagged saturated")
    _legend_outside(fig, axs[0])
    fig.suptitle(_title(flights, "Control inputs applied by the plant (torques body FRD)"))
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
        ax.ticklabel_format(axis="y", useOffset=False)
        floor = analysis.get("no_wind_floor", {}).get(a)
        if floor is not None:       # at its value: wind can lower an IAE below it (a push along the step)
            ax.axhline(floor, color="0.3", ls=":", lw=1.2, label="no-wind floor: SF without wind")
            ax.annotate(f"{floor:.4g}", (1.0, floor), xycoords=("axes fraction", "data"), xytext=(2, 0),
                        textcoords="offset points", fontsize=7, va="center", color="0.3")
        ax.set_title(a)
        ax.set_ylabel(f"IAE {a} ({AXIS_UNITS[a]} s)")
        ax.grid(True, axis="y", alpha=0.3)
    _legend_outside(fig, panels[0])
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
               save(figure_position(flights, plan), out / f"{prefix}position.png", dpi)]
    if plan is None or commands_heading_change(plan):
        written.append(save(figure_heading(flights, plan), out / f"{prefix}heading.png", dpi))
    written.append(save(figure_inputs(flights), out / f"{prefix}inputs.png", dpi))
    for name, fig in (("observer", figure_observer(flights)), ("weights", figure_weights(flights))):
        if fig is not None:
            written.append(save(fig, out / f"{prefix}{name}.png", dpi))
    return written


# ---------------------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------------------

def add_parser(sub):
    p = sub.add_parser("plot", help="figures from flight logs (wind, trajectory, position, heading, weights)",
                       description=__doc__.split("\n\n")[0] + "\n\n" + __doc__.split("\n\n")[1],
                       formatter_class=HelpFormatter, epilog=RELATIVE_PATHS)
    p.add_argument("log_dirs", nargs="+", metavar="LOG_DIR", help="directories with groundtruth.csv.gz (or an older groundtruth.csv)")
    p.add_argument("--labels", default=None, help="comma-separated legend labels, one per LOG_DIR "
                                                  "(default: the controller names in the logs)")
    p.add_argument("--out", default="plots", help="output directory, relative to the current folder (default ./plots)")
    p.add_argument("--mission", default=None, help="packaged mission name or file (default: the one in the logs)")
    p.add_argument("--dpi", type=flag_type(Count, "count"), default=110)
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
