"""`--lockstep-wait auto` measures the load at start: it spins only with two CPUs mostly idle."""
import pytest

from mission import launcher
from mission.launcher import SPIN_MIN_IDLE_CPUS, SPIN_WAIT_S, Placement, busy_cpus, placement


@pytest.mark.parametrize("load, wait", [(0.0, "spin"), (0.49, "spin"), (0.51, "block"), (1.0, "block"),
                                        (3.1, "block")])
def test_auto_blocks_when_the_two_cpus_are_busy(load, wait):
    assert SPIN_MIN_IDLE_CPUS == 1.5       # two CPUs: spin up to half a CPU of other work
    want = Placement("spin", 0, 1, SPIN_WAIT_S) if wait == "spin" else Placement("block", 0, 0, 0.0)
    assert placement("lockstep", "auto", {0, 1}, load=load) == want


def test_more_cpus_absorb_more_load():
    assert placement("lockstep", "auto", set(range(4)), load=2.4).wait == "spin"
    assert placement("lockstep", "auto", set(range(4)), load=2.6).wait == "block"


def test_an_explicit_choice_ignores_the_load():
    assert placement("lockstep", "spin", {0, 1}, load=8.0) == Placement("spin", 0, 1, SPIN_WAIT_S)
    assert placement("lockstep", "block", {0, 1}, load=0.0) == Placement("block", 0, 0, 0.0)
    assert placement("realtime", "auto", {0, 1}, load=8.0).wait == "free"


def _stat(busy_fraction):
    """A /proc/stat reader whose CPUs were `busy_fraction` busy between two reads (100 jiffies apart)."""
    calls = []

    def cpu_times():
        calls.append(1)
        n = len(calls)
        return 100 * n, 100 * n * (1.0 - busy_fraction)
    return cpu_times


def test_the_load_is_the_busy_share_of_the_cpus_over_a_short_window(monkeypatch):
    monkeypatch.setattr(launcher, "_cpu_times", _stat(0.75))
    monkeypatch.setattr(launcher.os, "cpu_count", lambda: 2)
    assert busy_cpus({0, 1}, window_s=0.0) == pytest.approx(1.5)     # 75 % of two CPUs: 0.5 idle -> block
    monkeypatch.setattr(launcher, "_cpu_times", _stat(0.75))
    assert placement("lockstep", "auto", {0, 1}).wait == "block"
    monkeypatch.setattr(launcher, "_cpu_times", _stat(0.1))
    assert placement("lockstep", "auto", {0, 1}).wait == "spin"


def test_the_real_proc_stat_gives_a_share_of_our_cpus():
    assert 0.0 <= busy_cpus({0, 1}, window_s=0.05) <= 2.0 + 1e-9


def test_without_proc_stat_the_load_average_is_used(monkeypatch):
    def no_proc_stat():
        raise OSError("no /proc/stat")
    monkeypatch.setattr(launcher, "_cpu_times", no_proc_stat)
    monkeypatch.setattr(launcher.os, "getloadavg", lambda: (2.0, 0.0, 0.0))
    monkeypatch.setattr(launcher.os, "cpu_count", lambda: 4)
    assert busy_cpus({0, 1}) == pytest.approx(1.0)         # half the machine's load falls on our two CPUs
    assert placement("lockstep", "auto", {0, 1}).wait == "block"
    monkeypatch.setattr(launcher.os, "getloadavg", lambda: (0.4, 0.0, 0.0))
    assert placement("lockstep", "auto", {0, 1}).wait == "spin"


def test_no_load_average_counts_as_idle(monkeypatch):
    def missing():
        raise OSError("no load average")
    monkeypatch.setattr(launcher, "_cpu_times", missing)
    monkeypatch.setattr(launcher.os, "getloadavg", missing)
    assert busy_cpus({0, 1}) == 0.0
