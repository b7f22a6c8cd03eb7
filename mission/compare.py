"""`sitl-mission compare`: a paired Monte-Carlo comparison of controllers on one mission, in-process.

One job = one seed x all controllers (the same Dryden noise stream for every controller of a seed, k-means
centres trained per seed on an independent realisation); the batch or the scalar engine flies them on any
concurrent.futures executor (mission.executors); mission.statistics reduces them to means, sample stds, 95 %
intervals, paired reductions against the baseline and win shares. The specification (pairing caveats,
engines, statistics, the --json shape, executors): docs/compare.md.
"""
from __future__ import annotations

import json
import math
import os
import re
import sys
import time
import typing
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace

import numpy as np

from offboard_ctrl.config import ControllerConfig
from offboard_ctrl.kinds import ControllerKind
from vehicle_interface.mission_files import resolve_mission
from offboard_ctrl.selection import add_rbf_arguments, check_controller, is_builtin
from vehicle_interface.waypoints import MissionPlan
from sitl_plant.config import PlantConfig
from sitl_plant.plant import PlantSim

from . import experiments as ex
from .batch import BatchTask, batch_unsupported, run_batch_task
from vehicle_interface.cli import RELATIVE_PATHS, HelpFormatter, flag_type
from vehicle_interface.yamlconfig import Count, Positive

from .executors import EXECUTORS, make_executor
from .inprocess import fly, start_state, train_centres, with_turbulence
from .metrics import iae_per_axis
from .statistics import mean_ci, paired_reduction_pct, reduction_pct, win_shares

AXES = ("x", "y", "z", "psi")
WIND_COLUMNS = ("gust_u_m_s", "gust_v_m_s", "gust_w_m_s")   # the wind itself (the force on a rigid body
# also depends on how the vehicle moves through it)
ENGINES = ("auto", "batch", "scalar")


# ---------------------------------------------------------------------------------------------------------
# Baseline
# ---------------------------------------------------------------------------------------------------------

def default_baseline(controllers) -> str:
    return ControllerKind.SF_DOBC if ControllerKind.SF_DOBC in controllers else controllers[0]


# ---------------------------------------------------------------------------------------------------------
# Jobs
# ---------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CompareJob:
    """One seed x all controllers (role 'seed'), or the no-wind SF floor (role 'floor')."""
    job: ex.Job
    axes: tuple
    role: str = "seed"
    tag: str = ""                     # groups the jobs of one comparison when several run together
    log_dir: str | None = None
    log_seeds: tuple | None = None    # None: log every seed (when log_dir is set)


def flight_meta(cj: CompareJob, kind: str, iae: dict) -> dict:
    j = cj.job
    return {"controller": kind, "seed": j.seed, "mission": j.plan.name, "duration_s": j.plan.duration_s,
            "coupling": j.plant_cfg.coupling, "fidelity": j.plant_cfg.fidelity,
            "wind": j.plant_cfg.wind.turbulence, "activation": j.ctrl_cfg.rbf.activation,
            "adaptation": j.ctrl_cfg.rbf.adaptation, "iae": iae, "tag": cj.tag}


def run_compare_job(cj: CompareJob) -> dict:
    """{'tag', 'role', 'seed', 'iae': {ctrl: {axis}}, 'weights': {ch: weight_growth}, 'held', 'guarded',
    'wind_mismatch_m_s'}; writes the flights' logs when asked."""
    from .logs import flight_dir, write_flight
    j = cj.job
    out = {"tag": cj.tag, "role": cj.role, "seed": j.seed, "iae": {}, "weights": {}, "held": {}, "guarded": {},
           "wind_mismatch_m_s": 0.0, "crashed": {}}
    centres = None
    if ControllerKind.SF_IDOBC in j.controllers:
        centres = train_centres(j.plant_cfg, j.vehicle, j.ctrl_cfg, j.ctrl_vehicle, j.plan, j.seed)
    log = cj.log_dir is not None and (cj.log_seeds is None or j.seed in cj.log_seeds)
    wind0 = None
    for kind in j.controllers:
        flight = fly(j.plant_cfg, j.vehicle, j.ctrl_cfg, j.ctrl_vehicle, kind, j.plan, j.seed,
                     centres=centres if kind == ControllerKind.SF_IDOBC else None)
        iae = iae_per_axis(flight.log, j.plan)
        if flight.crash is not None:        # an IAE up to a crash is no score: NaN, and the crash is reported
            iae = {a: math.nan for a in iae}
            out["crashed"][kind] = {"t_s": flight.crash[0], "reason": flight.crash[1]}
        out["iae"][kind] = {a: iae[a] for a in cj.axes}
        out["held"][kind], out["guarded"][kind] = int(flight.held_steps), int(flight.guarded_steps)
        if kind == ControllerKind.SF_IDOBC and flight.crash is None:   # a crashed flight's weights say nothing
            out["weights"] = {ch: ex.weight_growth(v) for ch, v in flight.monitor.items()}
        wind = np.column_stack([flight.log[c] for c in WIND_COLUMNS])
        if wind0 is None:
            wind0 = wind
        else:
            n = min(len(wind), len(wind0))
            out["wind_mismatch_m_s"] = max(out["wind_mismatch_m_s"], float(np.abs(wind[:n] - wind0[:n]).max()))
        if log:
            write_flight(flight_dir(cj.log_dir, kind if cj.role == "seed" else "no-wind-" + kind, j.seed),
                         flight, j.plan, flight_meta(cj, kind, out["iae"][kind]))
    return out


def run_task(task, on_progress=None) -> list:
    """The result dicts of one task: a CompareJob (one seed, scalar flights) or a batch.BatchTask (many seeds;
    `on_progress(fraction)` follows it)."""
    if isinstance(task, BatchTask):
        return run_batch_task(task, on_progress)
    return [run_compare_job(task)]


def task_size(task) -> int:
    """How many result dicts `run_task` returns (progress counts them)."""
    return task.n_results if isinstance(task, BatchTask) else 1


def run_chunk(jobs, reporter=None) -> list:
    """run_task for each job; `reporter(fraction of the chunk's results done)` follows batch tasks."""
    out = []
    sizes = [task_size(j) for j in jobs]
    total = sum(sizes) or 1
    for i, j in enumerate(jobs):
        before = sum(sizes[:i])
        report = None if reporter is None else (lambda f, b=before, n=sizes[i]: reporter((b + f * n) / total))
        out.extend(run_task(j, report))
    return out


class QueueReporter:
    """A picklable progress callback for a worker process: puts (chunk index, fraction done) on a
    multiprocessing.Manager queue that run_jobs drains while it waits."""

    def __init__(self, queue, index: int):
        self.queue, self.index = queue, index

    def __call__(self, fraction: float) -> None:
        self.queue.put((self.index, fraction))


# ---------------------------------------------------------------------------------------------------------
# Progress
# ---------------------------------------------------------------------------------------------------------

def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


class ProgressBar:
    """`[#####-----] 12/40 seeds  elapsed 01:02  ETA 03:25` on stderr: rewritten in place (carriage return)
    on a terminal; elsewhere one line at most every `period_s` seconds and at the end."""

    def __init__(self, total: int, label: str = "seeds", stream=None, width: int = 28, period_s: float = 10.0,
                 clock=time.monotonic):
        self.total, self.label, self.width, self.period_s, self.clock = total, label, width, period_s, clock
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = clock()
        self._last = -math.inf

    def line(self, done: int) -> str:
        elapsed = self.clock() - self.t0
        eta = elapsed / done * (self.total - done) if done else math.inf
        fill = int(self.width * done / self.total) if self.total else self.width
        return (f"[{'#' * fill}{'-' * (self.width - fill)}] {done}/{self.total} {self.label}  "
                f"elapsed {_clock(elapsed)}  ETA {_clock(eta)}")

    def __call__(self, done: int, total: int) -> None:
        """The `progress(done, total)` callback of run_jobs."""
        self.total = total
        self.update(done)

    def update(self, done: int) -> None:
        now = self.clock()
        if self.tty:
            self.stream.write("\r" + self.line(done) + ("\n" if done >= self.total else ""))
        elif done >= self.total or now - self._last >= self.period_s:
            self.stream.write(self.line(done) + "\n")
            self._last = now
        self.stream.flush()


def chunk_jobs(jobs, chunksize: int) -> list:
    """Consecutive CompareJobs in groups of `chunksize`; a BatchTask (many seeds already) is a chunk of its own."""
    step = max(1, chunksize)
    chunks = []
    for j in jobs:
        if isinstance(j, BatchTask) or not chunks or len(chunks[-1]) >= step or isinstance(chunks[-1][0], BatchTask):
            chunks.append([j])
        else:
            chunks[-1].append(j)
    return chunks


def run_jobs(jobs, executor: Executor | str | None = None, jobs_n: int | None = None, progress=None,
             chunksize: int = 1) -> list:
    """Results of run_compare_job for `jobs`, in job order. `executor`: None (serial, here), a name for
    make_executor (created and shut down here) or an Executor (left running). `progress(done, total)`."""
    jobs = list(jobs)
    total = sum(task_size(j) for j in jobs)
    if progress:
        progress(0, total)
    if executor is None:
        out = []
        for j in jobs:
            base = len(out)
            report = None if not progress else (lambda f, b=base, n=task_size(j): progress(b + int(f * n), total))
            out.extend(run_task(j, report))
            if progress:
                progress(len(out), total)
        return out
    own = isinstance(executor, str)
    pool = make_executor(executor, jobs_n) if own else executor
    chunks = chunk_jobs(jobs, chunksize)
    sizes = [sum(task_size(j) for j in c) for c in chunks]
    # batch tasks run for many seconds each: a local pool reports their progress through a queue
    manager = None
    if progress and isinstance(pool, ProcessPoolExecutor) and any(isinstance(j, BatchTask) for j in jobs):
        import multiprocessing
        manager = multiprocessing.Manager()
        queue = manager.Queue()
    try:
        futures = {pool.submit(run_chunk, c, QueueReporter(queue, i) if manager else None): i
                   for i, c in enumerate(chunks)}
        results = [None] * len(chunks)
        done, partial = 0, {}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.5 if manager else None, return_when=FIRST_COMPLETED)
            while manager is not None and not queue.empty():
                i, frac = queue.get()
                partial[i] = frac
            for fut in finished:
                i = futures[fut]
                results[i] = fut.result()
                done += len(results[i])
                partial.pop(i, None)
            if progress:
                progress(done + int(sum(f * sizes[i] for i, f in partial.items() if results[i] is None)), total)
    finally:
        if own:
            pool.shutdown(wait=True)
        if manager is not None:
            manager.shutdown()
    return [r for chunk in results for r in chunk]


# A batched pass costs about as much wall time as 10 scalar flights of the same mission, nearly whatever its size (numpy's
# per-call overhead; benchmarks/montecarlo.py), and a task with SF-iDOBC is two passes; with fewer seeds than this
# per task the scalar engine is as fast or faster.
MIN_SEEDS_PER_BATCH_TASK = 8


def batch_groups(n_seeds: int, workers: int) -> int:
    """How many batch tasks to split n_seeds into: one per worker, but at least MIN_SEEDS_PER_BATCH_TASK each."""
    return max(1, min(int(workers), n_seeds // MIN_SEEDS_PER_BATCH_TASK))


def build_batch_tasks(plan: MissionPlan, seeds, controllers, plant_cfg: PlantConfig, vehicle, ctrl_cfg, ctrl_vehicle,
                      axes=None, groups: int = 1, tag: str = "", floor: bool = True, floor_seed: int | None = None) -> list:
    """The seeds split into `groups` batch tasks (each two batched passes whose cost is dominated by numpy's
    per-call overhead, so more members per pass cost little more); the no-wind floor (on floor_seed, default the
    first seed: the scalar path's choice) rides with the first."""
    axes = tuple(axes or default_axes(plan))
    seeds = [int(s) for s in seeds]
    groups = max(1, min(int(groups), len(seeds)))
    chunks = [tuple(seeds[i::groups]) for i in range(groups)]
    fs = seeds[0] if floor_seed is None else int(floor_seed)
    return [BatchTask(plan, c, tuple(controllers), plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, axes,
                      fs if floor and i == 0 else None, tag) for i, c in enumerate(chunks)]


def choose_engine(engine: str, plant_cfg: PlantConfig, ctrl_cfg: ControllerConfig, log_dir=None,
                  seeds_per_worker: float | None = None) -> str:
    """'batch' or 'scalar' for engine auto|batch|scalar: auto takes the batch unless it cannot reproduce this
    configuration (batch.batch_unsupported), per-flight logs are asked for (the batch keeps none), or there are
    fewer than MIN_SEEDS_PER_BATCH_TASK seeds per worker (then the scalar engine is as fast)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}: choose one of {', '.join(ENGINES)}")
    if engine == "scalar":
        return "scalar"
    reason = batch_unsupported(plant_cfg, ctrl_cfg) or ("--log-dir writes every flight's logs (the batched "
                                                        "engine keeps none)" if log_dir is not None else None)
    if reason and engine == "batch":
        raise ValueError(f"engine batch cannot run this comparison: {reason}; use --engine scalar")
    if engine == "auto" and seeds_per_worker is not None and seeds_per_worker < MIN_SEEDS_PER_BATCH_TASK:
        return "scalar"
    return "scalar" if reason else "batch"


# ---------------------------------------------------------------------------------------------------------
# Building and analysing a comparison
# ---------------------------------------------------------------------------------------------------------

def default_axes(plan: MissionPlan) -> tuple:
    """x, y, z, and psi when the mission commands a heading change (hover: psi0 = pi/4 -> 0; square: none)."""
    yaws = {plan.start_yaw_rad} | {w.yaw_rad for w in plan.waypoints}
    return AXES if len(yaws) > 1 else AXES[:3]


def fidelities() -> tuple:
    """The plant fidelities sitl_plant.config.PlantConfig accepts (its Literal type)."""
    try:
        return typing.get_args(typing.get_type_hints(PlantConfig)["fidelity"]) or ("paper",)
    except Exception:           # an annotation that does not evaluate here: read the Literal's text
        return tuple(re.findall(r"['\"](\w+)['\"]", str(PlantConfig.__annotations__.get("fidelity", "")))) or ("paper",)


def configure_plant(plant_cfg: PlantConfig, wind: str | None, coupling: str | None,
                    fidelity: str | None) -> PlantConfig:
    cfg = with_turbulence(plant_cfg, wind, coupling)
    if fidelity is not None:
        if fidelity not in fidelities():
            raise ValueError(f"unknown fidelity {fidelity!r}: this plant has {', '.join(fidelities())}")
        cfg = replace(cfg, fidelity=fidelity)
    return cfg


def plant_config_error(plant_cfg: PlantConfig, vehicle, plan: MissionPlan) -> str | None:
    """Why the plant refuses this configuration (e.g. coupling matched with fidelity rigid_body), or None."""
    try:
        PlantSim(plant_cfg, vehicle, start_state(plan), 0)
    except ValueError as exc:
        return str(exc)
    return None


def build_jobs(plan: MissionPlan, seeds, controllers, plant_cfg: PlantConfig, vehicle, ctrl_cfg: ControllerConfig,
               ctrl_vehicle, axes=None, tag: str = "", log_dir=None, log_seeds=None, floor: bool = True,
               floor_seed: int | None = None) -> list:
    """The seed jobs of one comparison, then (floor=True) its no-wind SF job on floor_seed (default: the first
    seed; `repro` flies it on seed 0)."""
    axes = tuple(axes or default_axes(plan))
    controllers = tuple(controllers)
    log_dir = None if log_dir is None else str(log_dir)
    log_seeds = None if log_seeds is None else tuple(log_seeds)
    out = [CompareJob(ex.Job(plan.name, plan, int(s), plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, controllers),
                      axes, "seed", tag, log_dir, log_seeds) for s in seeds]
    if floor:
        fs = int(seeds[0]) if floor_seed is None else int(floor_seed)
        out.append(CompareJob(ex.Job(plan.name, plan, fs, plant_cfg.with_wind("none"), vehicle, ctrl_cfg,
                                     ctrl_vehicle, (ControllerKind.SF,)), axes, "floor", tag, None, None))
    return out


def _weights(rs) -> dict:
    rs = [r for r in rs if r["weights"]]
    if not rs:
        return {}
    return {ch: {"final_mean": float(np.mean([r["weights"][ch]["final"] for r in rs])),
                 "max": float(max(r["weights"][ch]["max"] for r in rs)),
                 "growing_seeds": [r["seed"] for r in rs if r["weights"][ch]["growing"]]}
            for ch in rs[0]["weights"]}


def _crashes(seeds_r, controllers, warnings: list) -> dict:
    """{controller: [{'seed', 't_s', 'reason'}]} of the crashed flights (sitl_plant.crash); one warning each."""
    crashed = {c: [{"seed": r["seed"], **r["crashed"][c]} for r in seeds_r if c in r.get("crashed", {})]
               for c in controllers}
    for c, cs in crashed.items():
        if cs:
            warnings.append(f"{c}: CRASHED on {len(cs)} of {len(seeds_r)} seeds (IAE NaN): " + "; ".join(
                f"seed {x['seed']} at t={x['t_s']:.2f} s: {x['reason']}" for x in cs[:3])
                + (" ..." if len(cs) > 3 else ""))
    return crashed


def analyze(results, controllers=None, baseline: str | None = None, axes=None, meta: dict | None = None) -> dict:
    """The comparison object (shape in the module docstring) from run_compare_job results of ONE comparison."""
    seeds_r = sorted((r for r in results if r.get("role", "seed") == "seed"), key=lambda r: r["seed"])
    floor_r = [r for r in results if r.get("role") == "floor"]
    if not seeds_r:
        raise ValueError("no seed results to analyse")
    controllers = list(controllers or seeds_r[0]["iae"])
    baseline = baseline or default_baseline(controllers)
    if baseline not in controllers:
        raise ValueError(f"baseline {baseline!r} is not among the controllers {controllers}")
    axes = list(axes or next(iter(seeds_r[0]["iae"].values())))
    per = {c: {a: np.array([r["iae"][c][a] for r in seeds_r]) for a in axes} for c in controllers}
    iae = {c: {a: {**_drop_n(mean_ci(per[c][a])), "per_seed": per[c][a].tolist()} for a in axes}
           for c in controllers}
    red = {}
    for c in controllers:
        if c == baseline:
            continue
        red[c] = {}
        for a in axes:
            r = paired_reduction_pct(per[baseline][a], per[c][a])
            bm, cm = float(per[baseline][a].mean()), float(per[c][a].mean())
            red[c][a] = {**_drop_n(mean_ci(r)), "per_seed": r.tolist(), "of_means": reduction_pct(bm, cm)}
    wins = {c: {} for c in controllers}
    for a in axes:
        for c, share in win_shares({c: per[c][a] for c in controllers}).items():
            wins[c][a] = share
    weights = _weights(seeds_r)
    held = {c: int(sum(r["held"][c] for r in seeds_r)) for c in controllers}
    guarded = {c: int(sum(r["guarded"][c] for r in seeds_r)) for c in controllers}
    mismatch = float(max(r["wind_mismatch_m_s"] for r in seeds_r))
    warnings = []
    for ch, w in weights.items():
        if w["growing_seeds"]:
            warnings.append(f"SF-iDOBC weights of channel {ch} still growing at the end of the flight (||Theta|| "
                            f"max {w['max']:.3g}; the adaptation law is not converging) on "
                            f"{len(w['growing_seeds'])} of {len(seeds_r)} seeds: {_seed_list(w['growing_seeds'])}")
    if any(w["growing_seeds"] for w in weights.values()):
        warnings.append("remedy: " + ex.growth_remedy((meta or {}).get("config", {}).get("adaptation", "paper")))
    crashed = _crashes(seeds_r, controllers, warnings)
    for c in controllers:
        if held[c] or guarded[c]:
            warnings.append(f"{c}: {held[c]} held (safe hover) and {guarded[c]} singularity-guarded control steps "
                            f"over all seeds")
    if mismatch > 0.0:
        warnings.append(f"the logged gusts differ between the controllers of a seed by up to {mismatch:.3g} m/s: "
                        f"with wind.advection air_relative the frozen Dryden field is stepped by the distance each "
                        f"vehicle flies, so the comparison is not exactly paired")
    out = dict(meta or {})
    out.update({"seeds": [r["seed"] for r in seeds_r], "controllers": controllers, "baseline": baseline,
                "axes": axes, "iae": iae,
                "no_wind_floor": {a: floor_r[0]["iae"]["SF"][a] for a in axes} if floor_r else {},
                "reduction_pct": red, "win_share": wins, "weights": weights, "held_steps": held,
                "guarded_steps": guarded, "wind_mismatch_m_s": mismatch, "warnings": warnings,
                "crashed": crashed, "status": "crashed" if any(crashed.values()) else "completed"})
    return out


def _drop_n(d: dict) -> dict:
    return {k: v for k, v in d.items() if k != "n"}


def _seed_list(seeds) -> str:
    return ", ".join(map(str, seeds[:20])) + (" ..." if len(seeds) > 20 else "")


def config_meta(plan: MissionPlan, plant_cfg: PlantConfig, ctrl_cfg: ControllerConfig) -> dict:
    return {"mission": plan.name, "duration_s": plan.duration_s,
            "config": {"coupling": plant_cfg.coupling, "fidelity": plant_cfg.fidelity,
                       "wind": plant_cfg.wind.turbulence, "physics_rate_hz": plant_cfg.physics_rate_hz,
                       "frame_rate_hz": plant_cfg.frame_rate_hz, "activation": ctrl_cfg.rbf.activation,
                       "adaptation": ctrl_cfg.rbf.adaptation}}


def json_safe(obj):
    """Non-finite floats -> None, numpy scalars -> Python numbers, recursively."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def num(v, width: int = 0) -> str:
    """Four significant digits (nan -> 'nan')."""
    s = "nan" if v is None or not math.isfinite(v) else f"{v:#.4g}".rstrip(".")
    return f"{s:>{width}}" if width else s


def spread(s: dict, sep: str = " +- ") -> str:
    """'mean +- std' ('mean +- n/a (1 seed)' when the std is undefined) of a mean_ci dict."""
    if s["std"] is None or not math.isfinite(s["std"]):
        return num(s["mean"]) + sep + "n/a (1 seed)"
    return num(s["mean"]) + sep + num(s["std"])


def interval(ci) -> str:
    """'[lo, hi]', or '' when it is undefined (one seed)."""
    if any(v is None or not math.isfinite(v) for v in ci):
        return ""
    return "[" + num(ci[0]) + ", " + num(ci[1]) + "]"


def seeds_text(seeds) -> str:
    s = list(seeds)
    contiguous = s == list(range(s[0], s[0] + len(s)))
    return (f"{s[0]}-{s[-1]}" if contiguous and len(s) > 1 else ",".join(map(str, s))) + f" ({len(s)})"


def format_text(a: dict) -> str:
    """The comparison as readable tables."""
    cfg = a.get("config", {})
    axes, ctrls = a["axes"], a["controllers"]
    w0, w = 22, 28
    lines = [f"sitl-mission compare: mission {a.get('mission', '?')} ({a.get('duration_s', math.nan):g} s), "
             f"seeds {seeds_text(a['seeds'])}, coupling {cfg.get('coupling')}, fidelity {cfg.get('fidelity')}, "
             f"wind {cfg.get('wind')}, {cfg.get('physics_rate_hz', math.nan):g} Hz physics / "
             f"{cfg.get('frame_rate_hz', math.nan):g} Hz control, RBF activation {cfg.get('activation')}, "
             f"adaptation {cfg.get('adaptation')}",
             "", "IAE per axis: mean +- std (ddof 1), and the 95 % confidence interval of the mean (Student t)",
             f"{'Controller':<{w0}}" + "".join(f"{ax:>{w}}" for ax in axes)]
    for c in ctrls:
        s = a["iae"][c]
        lines.append(f"{c:<{w0}}" + "".join(f"{spread(s[ax]):>{w}}" for ax in axes))
        if len(a["seeds"]) > 1:
            lines.append(f"{'':<{w0}}" + "".join(f"{interval(s[ax]['ci95']):>{w}}" for ax in axes))
    if a.get("no_wind_floor"):
        lines.append(f"{'No-wind floor (SF)':<{w0}}" + "".join(f"{num(a['no_wind_floor'][ax]):>{w}}" for ax in axes))
    if a["reduction_pct"]:
        lines += ["", f"Paired IAE reduction against {a['baseline']} (% per seed, positive = lower IAE than "
                      f"{a['baseline']}): mean [95 % CI]; 'of means' = reduction of the mean IAE"]
        for c, r in a["reduction_pct"].items():
            lines.append(f"{c:<{w0}}" + "".join(
                f"{(num(r[ax]['mean']) + ' ' + interval(r[ax]['ci95'])).strip():>{w}}"
                for ax in axes))
            lines.append(f"{'  of means':<{w0}}" + "".join(f"{num(r[ax]['of_means']):>{w}}" for ax in axes))
    lines += ["", "Win share (fraction of seeds with the lowest IAE; exact ties split)"]
    for c in ctrls:
        lines.append(f"{c:<{w0}}" + "".join(f"{a['win_share'][c][ax]:>{w}.2f}" for ax in axes))
    if a["weights"]:
        lines += ["", "SF-iDOBC weights ||Theta|| (final, mean over seeds / max over seeds): " + ",  ".join(
            f"{ch} {num(v['final_mean'])} / {num(v['max'])}" for ch, v in a["weights"].items())]
    if a.get("wind_mismatch_m_s") == 0.0:
        lines.append("Wind: identical for all controllers of a seed (largest difference 0 N).")
    for wmsg in a["warnings"]:
        lines.append("WARNING: " + wmsg)
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------------------

def _csv_list(text: str):
    return [t.strip() for t in text.split(",") if t.strip()]


def add_common_run_options(p, jobs_help="worker processes (default: all cores)"):
    p.add_argument("--jobs", type=flag_type(Count, "count"), default=os.cpu_count() or 1, help=jobs_help)
    p.add_argument("--executor", choices=EXECUTORS, default="process",
                   help="process: local process pool (default); serial: this process; dask, ray: see --address")
    p.add_argument("--address", default=None, help="dask scheduler or ray cluster address (default: local)")
    p.add_argument("--chunksize", type=flag_type(Count, "count"), default=1, help="seeds per task, scalar engine (default 1)")
    p.add_argument("--engine", choices=ENGINES, default="auto",
                   help="batch: many seeds per numpy step, one task per worker; scalar: one flight at a time "
                        "(the code the processes run); auto (default): batch from 8 seeds per worker, unless the "
                        "configuration or --log-dir needs scalar")
    p.add_argument("--plant-config", default=None, help="plant YAML (default: the packaged one)")
    p.add_argument("--controller-config", default=None, help="controller YAML (default: the packaged one)")


def add_parser(sub):
    p = sub.add_parser("compare", help="paired Monte-Carlo comparison of controllers on one mission (in-process)",
                       description=__doc__.split("\n\n")[0], formatter_class=HelpFormatter, epilog=RELATIVE_PATHS)
    p.add_argument("mission", help="packaged mission name (hover, square) or a mission file")
    p.add_argument("--controllers", type=_csv_list, default=list(ControllerKind),
                   help="comma-separated, e.g. SF,SF-DOBC,SF-iDOBC (default); package.module:Class is your own "
                        "(docs/controllers.md)")
    p.add_argument("--seeds", type=ex.seeds_arg, default=list(range(1, 11)), help="e.g. 1-100 or 1,4,9 (default 1-10)")
    p.add_argument("--baseline", default=None, help="reductions are against this controller "
                                                    "(default: SF-DOBC if listed, else the first one)")
    p.add_argument("--coupling", choices=("force", "matched"), default=None, help="default: the plant config's")
    p.add_argument("--fidelity", default=None, help=f"plant fidelity ({', '.join(fidelities())}; default: the "
                                                    f"plant config's)")
    p.add_argument("--wind", choices=("none", "light", "moderate", "severe"), default="light")
    p.add_argument("--axes", type=_csv_list, default=None,
                   help="default: x,y,z plus psi when the mission commands a heading change")
    p.add_argument("--duration-s", type=flag_type(Positive, "number"), default=None,
                   help="hold the last waypoint until this time (default: the mission's own length)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.add_argument("--boxplot", default=None, metavar="FILE.png",
                   help="box plot of IAE per controller and axis (default: none)")
    p.add_argument("--log-dir", default=None,
                   help="write <dir>/<controller>/seed-<n>/groundtruth.csv etc. (default: no logs)")
    p.add_argument("--log-seeds", type=ex.seeds_arg, default=None, help="with --log-dir: only these seeds (default all)")
    add_common_run_options(p)
    add_rbf_arguments(p)
    p.set_defaults(func=cmd_compare)
    return p


def run_comparison(plan, seeds, controllers, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, axes=None,
                   baseline=None, executor="process", jobs=None, chunksize=1, log_dir=None, log_seeds=None,
                   progress=None, engine: str = "auto") -> dict:
    """Build, run and analyse one comparison; returns the JSON-shaped dict (with 'engine': batch | scalar)."""
    for c in controllers:
        check_controller(c)             # ValueError naming the choices, or why a package.module:Class does not load
    axes = tuple(axes or default_axes(plan))
    for ax in axes:
        if ax not in AXES:
            raise ValueError(f"unknown axis {ax!r}: choose from {', '.join(AXES)}")
    if baseline is not None and baseline not in controllers:
        raise ValueError(f"baseline {baseline!r} is not among the controllers")
    err = plant_config_error(plant_cfg, vehicle, plan)
    if err:
        raise ValueError(err)
    workers = jobs or os.cpu_count() or 1
    own = [c for c in controllers if not is_builtin(c)]
    if own and engine == "batch":
        raise ValueError(f"engine batch flies only the built-in controllers, not {', '.join(own)}; use --engine scalar")
    chosen = "scalar" if own else choose_engine(engine, plant_cfg, ctrl_cfg, log_dir, len(seeds) / workers)
    t0 = time.monotonic()
    if chosen == "batch":
        cjobs = build_batch_tasks(plan, seeds, controllers, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, axes,
                                  groups=batch_groups(len(seeds), workers))
    else:
        cjobs = build_jobs(plan, seeds, controllers, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, axes, "",
                           log_dir, log_seeds)
    results = run_jobs(cjobs, executor, jobs, progress, chunksize)
    out = analyze(results, controllers, baseline, axes, config_meta(plan, plant_cfg, ctrl_cfg))
    out["engine"] = chosen
    out["wall_time_s"] = time.monotonic() - t0
    return out


def cmd_compare(args) -> int:
    plan = ex.extended(resolve_mission(args.mission), args.duration_s)
    plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle = ex.load_configs(args.plant_config, args.controller_config,
                                                                  args.adaptation, args.activation)
    try:
        plant_cfg = configure_plant(plant_cfg, args.wind, args.coupling, args.fidelity)
        bar = ProgressBar(len(args.seeds) + 1, "jobs (seeds + no-wind floor)")
        a = run_comparison(plan, args.seeds, args.controllers, plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle,
                           args.axes, args.baseline, args.executor, args.jobs, args.chunksize, args.log_dir,
                           args.log_seeds, bar, args.engine)
    except (ValueError, RuntimeError) as exc:
        print(f"sitl-mission compare: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(json_safe(a)))
        for wmsg in a["warnings"]:          # warnings always reach the user, also with --json
            print("WARNING: " + wmsg, file=sys.stderr)
    else:
        print(format_text(a))
    if args.boxplot:
        from .plots import PlotError, boxplot
        try:
            boxplot(a, args.boxplot)
        except PlotError as exc:
            print(f"sitl-mission compare: {exc}", file=sys.stderr)
            return 2
        print(f"box plot: {args.boxplot}", file=sys.stderr)
    if args.log_dir:
        print(f"flight logs: {args.log_dir}/<controller>/seed-<n>/", file=sys.stderr)
    print(f"wall time {a['wall_time_s']:.1f} s", file=sys.stderr)
    return 0
