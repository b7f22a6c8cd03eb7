"""An in-memory PX4 / ArduCopter for the autopilot links' tests: the plant's px4 / ardupilot dialect (its commander,
parameters and inner loops model the firmware) on tests/mavpeer.memory_net, stepped one frame at a time in
simulated time, single-threaded and deterministic.

The controller side's transport (`World.ctrl`) steps the plant whenever the controller waits for a datagram, and
`World.now` (the plant's simulated time) is every clock of the controller side, so a whole handshake, mission
and hand-back runs in a few seconds of wall time. `World.at(t_s, fn)` runs fn(world) once the simulated time
reaches t_s; `World.silent` drops everything the plant sends to the controller (a lost link).
"""
from __future__ import annotations

import dataclasses

from pymavlink.dialects.v20 import common as mavlink

from mavpeer import memory_net
from sitl_plant.config import load_plant_config
from sitl_plant.process import PlantProcess, RunOptions
from sitl_plant.telemetry import fields_from_sensors
from vehicle_interface.frames import flu_from_frd
from vehicle_interface.vehicle import load_vehicle

CFG = load_plant_config()


class World:
    def __init__(self, dialect: str, log_dir, start_ned_m=(0.0, 0.0, 0.0)):
        mav = dataclasses.replace(CFG.mavlink, dialect=dialect, controller_address="ctrl:2", gcs_address="gcs:3")
        # 250 Hz frames on 500 Hz physics: PX4 SIH's rate, and a quarter of the packaged plant's cost per second
        cfg = dataclasses.replace(CFG, mavlink=mav, clock=dataclasses.replace(CFG.clock, mode="realtime"),
                                  physics_rate_hz=500.0, frame_rate_hz=250.0)
        self.plant_t, ctrl_t, self.gcs_t = memory_net()
        self.proc = PlantProcess(cfg, load_vehicle(), RunOptions(start_ned_m=start_ned_m, log_dir=log_dir),
                                 self.plant_t)
        self.proc.clock.booting = False
        self.proc.clock.on_target = lambda sp: None
        self.dt_s = self.proc.frame_us * 1e-6
        self.ctrl = SteppedTransport(ctrl_t, self)
        self.silent = False
        self.frames = 0
        self._due = []
        self.setpoints_after = {}            # label -> SET_ATTITUDE_TARGETs the plant received since mark(label)
        self._gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    @property
    def autopilot(self):
        return self.proc.autopilot

    @property
    def commander(self):
        return self.proc.autopilot.commander

    def now(self) -> float:
        return self.proc.plant.time_s

    def at(self, t_s: float, fn) -> None:
        self._due.append((t_s, fn))

    def received(self, name: str = "SET_ATTITUDE_TARGET") -> int:
        return self.proc.link.received.get(name, 0)

    def gcs_command(self, command: int, *params) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        msg = mavlink.MAVLink_command_long_message(1, 1, command, 0, *p)
        self.proc.link.handle_datagram(msg.pack(self._gcs), self.gcs_t.address)

    def step(self) -> None:
        """One frame of sitl_plant.process._run_vehicle, without the wall clock."""
        p = self.proc
        for t_s, fn in [d for d in self._due if d[0] <= self.now()]:
            self._due.remove((t_s, fn))
            fn(self)
        for data, addr in self.plant_t.recv(0.0):
            p.link.handle_datagram(data, addr)
        plant = p.plant
        fields = fields_from_sensors(plant.sensors())
        p.link.send_frame(p.codec.encode_frame(fields), fields)
        (thrust_n, torque_frd_nm), out = p.autopilot.actuate(fields, plant.time_us, plant.landed, self.dt_s)
        plant.armed = p.autopilot.commander.armed
        plant.apply_physical((thrust_n, *flu_from_frd(torque_frd_nm)))
        if out:
            p.link.send_out(out)
        plant.step_frame()
        self.frames += 1
        if self.silent:
            self.ctrl.inner.recv(0.0)

    def close(self) -> None:
        self.proc._close(0)


class SteppedTransport:
    """The controller's MemoryTransport; waiting for a datagram steps the plant instead of sleeping."""

    def __init__(self, inner, world: World):
        self.inner, self.world = inner, world
        self.address = inner.address

    def recv(self, timeout_s: float):
        got = self.inner.recv(0.0)
        end = self.world.now() + timeout_s
        while not got and self.world.now() < end:
            self.world.step()
            got = self.inner.recv(0.0)
        return got

    def recv_pending(self, limit: int):
        return self.inner.recv_pending(limit)

    def send(self, data: bytes, addr=None) -> None:
        self.inner.send(data, addr)

    def resolve(self, addr):
        return addr

    def close(self) -> None:
        self.inner.close()
