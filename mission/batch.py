"""Many in-process flights of one mission at once: sitl_plant.batch + offboard_ctrl.batch, joined as
mission.inprocess.fly joins the scalar cores (telemetry and normalised controls rounded to float32 as on the
wire). Pure: no IO. Each member has its own controller kind, wind seed and k-means centres; all fly the same
mission with the same plant and controller configs (the wind turbulence may differ per member: the no-wind
floor). Per member it returns what a Monte-Carlo comparison needs, accumulated online (no logs kept):

- IAE per axis, Eq. (42), as mission.metrics.iae_per_axis computes it from a ground-truth log: the trapezoid
  rule on each frame interval [t_k, t_k+1) with the reference of that interval;
- held and guarded control steps; for SF-iDOBC the weight norm statistics of experiments.weight_growth;
- with record_errors, e = w - w_m at every control step (the k-means training flight, Section 3.3.2).

Numbers agree with the scalar path within 1e-6 relative (tests/test_batch.py): the last-bit differences of numpy's
sin/cos/exp against math's, sometimes amplified by the float32 rounding of the telemetry, and sums taken in
sequence where numpy's are pairwise; `batch_unsupported` names configurations the batch does not reproduce.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from offboard_ctrl.batch import ControllerBatch, normalized_controls
from offboard_ctrl.config import ControllerConfig
from offboard_ctrl.controllers import CHANNELS, RbfCentres
from offboard_ctrl.kinds import ControllerKind
from vehicle_interface.waypoints import MissionPlan
from sitl_plant.batch import PlantBatch, WindBatch, telemetry_fields, unsupported_reason
from sitl_plant.config import PlantConfig, WindConfig
from sitl_plant.crash import crash_mask, crash_reason
from vehicle_interface.actuators import ActuatorSetpoint
from vehicle_interface.vehicle import VehicleParams

from .inprocess import centres_from_errors as inprocess_centres
from .inprocess import start_state, training_seed


@dataclass(frozen=True)
class Member:
    """One flight of a batch: controller kind, plant seed, optional wind config (default: the plant config's)."""
    kind: str
    seed: int
    centres: RbfCentres | None = None
    wind: WindConfig | None = None


@dataclass
class BatchResult:
    iae: list                 # per member {'x', 'y', 'z', 'psi'}
    held: np.ndarray          # (B,) held control steps
    guarded: np.ndarray       # (B,) singularity-guarded control steps
    weights: list             # per member {channel: {'final', 'max', 'growing'}} (SF-iDOBC), else {}
    errors: dict | None       # record_errors: {channel: (frames, n, B)} of e = w - w_m
    crash: list               # per member None or (t_s, reason): sitl_plant.crash, as mission.inprocess.Flight.crash
    frames: np.ndarray        # (B,) frames flown: to the crash frame included, as the scalar flight stops there


def batch_unsupported(plant_cfg: PlantConfig, ctrl_cfg: ControllerConfig) -> str | None:
    """Why this configuration needs the scalar path, or None."""
    return unsupported_reason(plant_cfg)


def _f32(a: np.ndarray) -> np.ndarray:
    """Round to float32 and back, as packing into a MAVLink float field does (mission.inprocess.f32)."""
    return a.astype(np.float32).astype(np.float64)


def fly_batch(plant_cfg: PlantConfig, vehicle: VehicleParams, ctrl_cfg: ControllerConfig, ctrl_vehicle: VehicleParams,
              members, plan: MissionPlan, duration_s: float | None = None, record_errors=False,
              on_progress=None) -> BatchResult:
    """Fly `plan` once per member, all members stepped together. `record_errors`: True (every member) or the
    indices of the members whose e = w - w_m is kept (errors[ch] then has one column per listed member).
    `on_progress(fraction)` is called every 500 frames (and at the end) if given."""
    members = list(members)
    b = len(members)
    if record_errors is True:
        record_errors = list(range(b))
    rec = np.asarray(record_errors or [], int)
    record_errors = rec.size > 0
    winds = [m.wind or plant_cfg.wind for m in members]
    sources, src = {}, []
    for m, w in zip(members, winds):
        src.append(sources.setdefault((m.seed, w), len(sources)))
    dt_us = int(round(1e6 / plant_cfg.physics_rate_hz))
    start = start_state(plan)
    wind = WindBatch([w for _, w in sources], [s for s, _ in sources], start[2], 1.0 / plant_cfg.physics_rate_hz,
                     dt_us)
    plant = PlantBatch(plant_cfg, vehicle, start, wind, src, imu_seeds=[m.seed for m in members])
    frame_us = plant_cfg.physics_steps_per_frame * dt_us
    ctrl = ControllerBatch(ctrl_cfg, ctrl_vehicle, [m.kind for m in members], [m.centres for m in members],
                           plant_cfg.frame_rate_hz, frame_dt_s=frame_us * 1e-6, track_error=record_errors)
    frames = int(round((duration_s or plan.duration_s) * plant_cfg.frame_rate_hz))
    times = [k * frame_us * 1e-6 for k in range(frames + 1)]
    refs = []
    for t in times[:-1]:
        pos, yaw = plan.reference_at(t)
        refs.append((float(pos[0]), float(pos[1]), float(pos[2]), float(yaw)))
    ref_arr = np.array(refs)                                                  # (frames, 4)
    iae = np.zeros((4, b))
    if record_errors:
        err_xyz = np.empty((frames, 4, 3, rec.size))
        err_psi = np.empty((frames, 2, rec.size))
        all_rec = rec.size == b and np.array_equal(rec, np.arange(b))
    quarter = max(frames // 4, 1)
    w_max = np.zeros((4, b))
    w_early = np.zeros((4, b))
    w_late = np.zeros((4, b))
    w_final = np.zeros((4, b))

    def outputs():
        s = plant.state
        return np.array([s[0], s[1], s[2], s[8]])

    q_prev = outputs()
    crashes = _Crashes(plant_cfg.crash, b, frames)
    for k in range(frames):
        meas = _f32(telemetry_fields(plant.sensors()))
        thrust, torque = ctrl.step(meas, refs[k])
        controls = _f32(normalized_controls(thrust, torque, ctrl_vehicle))
        plant.apply_setpoint(ActuatorSetpoint.from_controls(controls))
        if record_errors:
            err_xyz[k] = ctrl.e if all_rec else ctrl.e[:, :, rec]
            err_psi[k] = ctrl.e_psi if all_rec else ctrl.e_psi[:, rec]
        if ctrl.has_rbf:
            norms = ctrl.theta_norms()
            np.maximum(w_max, norms, out=w_max)
            if quarter <= k < 2 * quarter:
                w_early += norms
            if k >= frames - quarter:
                w_late += norms
            if k == frames - 1:
                w_final = norms
        plant.step_frame()
        q = outputs()
        r = ref_arr[k].reshape(4, 1)
        step = ((times[k + 1] - times[k]) * 0.5) * (np.abs(r - q_prev) + np.abs(r - q))
        iae += crashes.stopped(step)
        q_prev = q
        crashes.check(k, plant, ctrl)
        if on_progress is not None and ((k + 1) % 500 == 0 or k + 1 == frames):
            on_progress((k + 1) / frames)
    axes = ("x", "y", "z", "psi")
    iae_list = [{a: float(iae[i, j]) for i, a in enumerate(axes)} for j in range(b)]
    weights = _weight_growth(members, w_early, w_late, w_final, w_max, quarter, frames)
    errors = None
    if record_errors:
        errors = {ch: err_xyz[:, :, i, :] for i, ch in enumerate("xyz")}
        errors["psi"] = err_psi
    held, guarded = crashes.steps(ctrl)
    return BatchResult(iae_list, held, guarded, weights, errors, crashes.crash, crashes.flown)


class _Crashes:
    """sitl_plant.crash per member after each frame: crash_mask (and the plant's crash touchdowns) flag, the scalar
    crash_reason decides and says why (one text for both engines); a member crashes once."""

    def __init__(self, limits, b: int, frames: int):
        self.limits = limits
        self.crashed = np.zeros(b, bool)
        self.any = False
        self.crash = [None] * b            # (t_s, reason)
        self.flown = np.full(b, frames)     # frames flown, the crash frame included
        self.counts = {}                    # member: (held, guarded) control steps at its crash

    def stopped(self, iae_step: np.ndarray) -> np.ndarray:
        """The frame's IAE increment (4, B) with the crashed members' zeroed: their IAE stops at the crash."""
        if self.any:
            iae_step[:, self.crashed] = 0.0
        return iae_step

    def steps(self, ctrl: ControllerBatch):
        """(held, guarded) control steps per member, a crashed member's counted up to its crash."""
        held, guarded = ctrl.held_steps.copy(), ctrl.guarded_steps.copy()
        for j, (h, g) in self.counts.items():
            held[j], guarded[j] = h, g
        return held, guarded

    def check(self, k: int, plant: PlantBatch, ctrl: ControllerBatch):
        lim = self.limits
        new = crash_mask(plant.state, lim.box, lim.max_tilt_deg)
        if self.any or plant.touchdowns_seen:
            new = (new | plant.touchdown_crash) & ~self.crashed
        if not new.any():
            return
        for j in np.flatnonzero(new):
            reason = crash_reason(plant.state[:, j].tolist(), plant.touchdowns[j], lim.box, lim.max_tilt_deg)
            if reason is not None:
                self.crashed[j], self.any = True, True
                self.crash[j], self.flown[j] = (plant.time_us * 1e-6, reason), k + 1
                self.counts[j] = (ctrl.held_steps[j], ctrl.guarded_steps[j])


def _weight_growth(members, w_early, w_late, w_final, w_max, quarter: int, frames: int) -> list:
    """Per member, experiments.weight_growth from the running sums of ||Theta|| ((4, B) arrays) over the second
    and the last quarter of the flight ({} for members without the RBF)."""
    n_early = max(0, min(2 * quarter, frames) - quarter)
    n_late = min(quarter, frames)
    weights = []
    for j, m in enumerate(members):
        if m.kind != ControllerKind.SF_IDOBC:
            weights.append({})
            continue
        wj = {}
        for i, ch in enumerate(CHANNELS):
            early = w_early[i, j] / n_early if n_early else math.nan
            late = w_late[i, j] / n_late if n_late else math.nan
            wj[ch] = {"final": float(w_final[i, j]), "max": float(w_max[i, j]),
                      "growing": bool(late > 1.0 and late > 1.5 * early)}
        weights.append(wj)
    return weights


def centres_from_errors(errors: dict, seeds, ctrl_cfg: ControllerConfig, frames=None) -> list:
    """inprocess.centres_from_errors per seed: column j of errors[ch] belongs to seeds[j]; with `frames`, only
    its first frames[j] rows (a crashed training flight's, as the scalar one stops at the crash)."""
    n = [None] * len(seeds) if frames is None else [int(f) for f in frames]
    return [inprocess_centres({ch: np.ascontiguousarray(e[:n[j], :, j]) for ch, e in errors.items()}, seed, ctrl_cfg)
            for j, seed in enumerate(seeds)]


def train_centres_batch(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle, plan, seeds) -> list:
    """mission.inprocess.train_centres for many seeds in one batch: SF flights on training_seed(seed), e logged,
    k-means per seed with its own Generator (seed + kmeans_seed_offset)."""
    flights = fly_batch(plant_cfg, vehicle, ctrl_cfg, ctrl_vehicle,
                        [Member(ControllerKind.SF, training_seed(s)) for s in seeds], plan, record_errors=True)
    return centres_from_errors(flights.errors, seeds, ctrl_cfg, flights.frames)


# ---------------------------------------------------------------------------------------------------------
# Monte-Carlo tasks (mission.compare): one group of seeds, all controllers, in two batched passes
# ---------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BatchTask:
    """Seeds x controllers of one comparison (plus, with `floor`, the no-wind SF flight on floor_seed).

    Pass 1 flies every controller but SF-iDOBC, the k-means training flights (SF on training_seed(seed)) and the
    floor together; k-means per seed; pass 2 flies SF-iDOBC with those centres."""
    plan: MissionPlan
    seeds: tuple
    controllers: tuple
    plant_cfg: PlantConfig
    vehicle: VehicleParams
    ctrl_cfg: ControllerConfig
    ctrl_vehicle: VehicleParams
    axes: tuple
    floor_seed: int | None = None
    tag: str = ""

    @property
    def n_results(self) -> int:
        return len(self.seeds) + (self.floor_seed is not None)


def run_batch_task(task: BatchTask, on_progress=None) -> list:
    """mission.compare.run_compare_job's result dicts for every seed of the task (and the floor), in order.
    `on_progress(fraction of the task done)`, if given, is called as the passes go."""
    seeds, plan = list(task.seeds), task.plan
    idobc = ControllerKind.SF_IDOBC in task.controllers
    plain = [c for c in task.controllers if c != ControllerKind.SF_IDOBC]
    members = [Member(c, s) for s in seeds for c in plain]
    n_plain = len(members)
    if idobc:
        members += [Member(ControllerKind.SF, training_seed(s)) for s in seeds]
    if task.floor_seed is not None:
        members.append(Member(ControllerKind.SF, task.floor_seed, wind=replace(task.plant_cfg.wind, turbulence="none")))
    args = (task.plant_cfg, task.vehicle, task.ctrl_cfg, task.ctrl_vehicle)
    share = 0.5 if idobc else 1.0

    def stage(offset):
        return None if on_progress is None else (lambda f: on_progress(offset + share * f))

    first = fly_batch(*args, members, plan, record_errors=list(range(n_plain, n_plain + len(seeds))) if idobc else False,
                      on_progress=stage(0.0))
    out = [{"tag": task.tag, "role": "seed", "seed": s, "iae": {}, "weights": {}, "held": {}, "guarded": {},
            "wind_mismatch_m_s": 0.0, "crashed": {}} for s in seeds]

    def put(res, j, kind, r):
        r["iae"][kind] = {a: res.iae[j][a] for a in task.axes}
        r["held"][kind], r["guarded"][kind] = int(res.held[j]), int(res.guarded[j])
        if res.crash[j] is not None:        # as mission.compare.run_compare_job: NaN, and the crash is reported
            r["iae"][kind] = {a: math.nan for a in task.axes}
            r["crashed"][kind] = {"t_s": res.crash[j][0], "reason": res.crash[j][1]}
        elif kind == ControllerKind.SF_IDOBC:
            r["weights"] = res.weights[j]

    for j in range(n_plain):
        put(first, j, members[j].kind, out[j // len(plain)])
    if idobc:
        centres = centres_from_errors(first.errors, seeds, task.ctrl_cfg, first.frames[n_plain:n_plain + len(seeds)])
        second = fly_batch(*args, [Member(ControllerKind.SF_IDOBC, s, c) for s, c in zip(seeds, centres)], plan,
                           on_progress=stage(0.5))
        for j in range(len(seeds)):
            put(second, j, "SF-iDOBC", out[j])
    for r in out:                       # the controllers in the order asked
        for key in ("iae", "held", "guarded"):
            r[key] = {c: r[key][c] for c in task.controllers}
    if task.floor_seed is not None:
        j = len(members) - 1
        floor = {"tag": task.tag, "role": "floor", "seed": task.floor_seed, "iae": {}, "weights": {}, "held": {},
                 "guarded": {}, "wind_mismatch_m_s": 0.0, "crashed": {}}
        put(first, j, ControllerKind.SF, floor)
        out.append(floor)
    return out
