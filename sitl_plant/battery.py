"""A simple battery for the vehicle dialects (optional): constant current draw, linear voltage. Pure.

remaining = 1 - consumed_mah / capacity_mah, consumed_mah += current_a * dt_s / 3.6 (mAh = A s / 3.6);
current_a = armed_current_a when armed, idle_current_a when not; voltage_v = cells * (empty_cell_v +
(full_cell_v - empty_cell_v) * remaining). The commander compares `remaining_01` (PX4 BAT_*_THR) or `voltage_v`
(ArduCopter BATT_LOW_VOLT / BATT_CRT_VOLT) with the firmware's thresholds.
"""
from __future__ import annotations

from dataclasses import dataclass

from vehicle_interface.yamlconfig import Count, NonNegative, Positive


@dataclass(frozen=True)
class BatteryConfig:
    """The battery (plant.yaml `battery:`, read by the strict loader; null there = no battery modelled)."""
    capacity_mah: Positive = 5000.0
    cells: Count = 4
    full_cell_v: Positive = 4.2
    empty_cell_v: Positive = 3.5
    armed_current_a: NonNegative = 20.0      # about a 1.5 kg quadrotor's hover
    idle_current_a: NonNegative = 0.5
    start_remaining_01: NonNegative = 1.0

    def validate(self):
        if not self.empty_cell_v < self.full_cell_v:
            raise ValueError("empty_cell_v must be < full_cell_v")
        if self.start_remaining_01 > 1.0:
            raise ValueError("start_remaining_01 must be <= 1")


class Battery:
    def __init__(self, cfg: BatteryConfig = BatteryConfig()):
        self.cfg = cfg
        self.consumed_mah = (1.0 - cfg.start_remaining_01) * cfg.capacity_mah
        self.current_a = cfg.idle_current_a

    def step(self, dt_s: float, armed: bool):
        self.current_a = self.cfg.armed_current_a if armed else self.cfg.idle_current_a
        self.consumed_mah = min(self.cfg.capacity_mah, self.consumed_mah + self.current_a * dt_s / 3.6)

    @property
    def remaining_01(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.cfg.capacity_mah)

    @property
    def voltage_v(self) -> float:
        c = self.cfg
        return c.cells * (c.empty_cell_v + (c.full_cell_v - c.empty_cell_v) * self.remaining_01)
