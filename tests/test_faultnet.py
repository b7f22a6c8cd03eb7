"""benchmarks/faultnet.py: the faulty link's statistics, the relay's delivery and delays, and a lockstep flight
through a lossy, duplicating, reordering relay (fly_two_process's interpose hook) equal to the direct one."""
import random
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import faultnet  # noqa: E402
from faultnet import LinkFaults, Relay, release_delays  # noqa: E402


def test_loss_duplicate_and_delay_follow_the_probabilities():
    f = LinkFaults(loss=0.2, delay_s=0.01, jitter_s=0.004, duplicate=0.1)
    rng = random.Random(7)
    out = [release_delays(f, rng) for _ in range(20000)]
    lost = sum(1 for d in out if not d) / len(out)
    dup = sum(1 for d in out if len(d) == 2) / sum(1 for d in out if d)
    assert abs(lost - 0.2) < 0.012 and abs(dup - 0.1) < 0.01       # > 4 binomial std
    delays = [x for d in out for x in d]
    assert min(delays) >= 0.01 and max(delays) <= 0.014
    assert abs(np.mean(delays) - 0.012) < 1e-4                      # uniform jitter: mean half of it


def test_reorder_holds_back_and_the_seed_repeats():
    f = LinkFaults(reorder=0.25, reorder_hold_s=0.005)
    a = [release_delays(f, random.Random(3)) for _ in range(3)]
    assert a[0] == a[1] == a[2]
    held = [release_delays(f, r) for r in [random.Random(5)] for _ in range(8000)]
    share = sum(1 for d in held if d == (0.005,)) / len(held)
    assert abs(share - 0.25) < 0.02 and all(d in ((0.0,), (0.005,)) for d in held)


@pytest.mark.parametrize("bad", [dict(loss=1.5), dict(duplicate=-0.1), dict(delay_s=-1.0), dict(jitter_s=float("nan"))])
def test_bad_faults_are_refused(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        LinkFaults(**bad)


def _sock():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


def test_relay_delivers_both_ways_after_the_delay_and_counts_losses():
    a, b = _sock(), _sock()
    relay = Relay(a.getsockname(), b.getsockname(), LinkFaults(delay_s=0.03), LinkFaults(loss=0.5), seed=2)
    stop = threading.Event()
    th = threading.Thread(target=relay.run, args=(stop,), daemon=True)
    th.start()
    try:
        t0 = time.monotonic()
        a.sendto(b"hello", ("127.0.0.1", relay.port_a))
        data, src = b.recvfrom(100)
        assert data == b"hello" and time.monotonic() - t0 >= 0.03
        assert src[1] == relay.port_b                    # B sees A behind the relay's B side
        for i in range(200):
            b.sendto(i.to_bytes(2, "big"), ("127.0.0.1", relay.port_b))
        got = []
        a.settimeout(0.3)
        try:
            while True:
                got.append(a.recvfrom(100)[0])
        except socket.timeout:
            pass
        st = relay.stats["b_to_a"]
        assert st["received"] == 200 and st["sent"] == len(got) == 200 - st["dropped"]
        assert 60 < st["dropped"] < 140
    finally:
        stop.set()
        th.join(2)
        relay.close()
        a.close()
        b.close()


def test_flood_payloads_mix_oversized_and_short():
    p = faultnet.flood_payloads(random.Random(1), 0.5, pool=200)
    big = [x for x in p if len(x) == faultnet.OVERSIZED_BYTES]
    assert 70 < len(big) < 130 and all(1 <= len(x) <= 301 for x in p if len(x) != faultnet.OVERSIZED_BYTES)


@pytest.mark.e2e
def test_lockstep_through_a_faulty_relay_is_the_direct_flight(tmp_path):
    """Lockstep re-sends what is lost and ignores duplicates: the ground truth is bit for bit the direct one."""
    from mission.launcher import fly_two_process
    from mission.logs import read_groundtruth
    mission = tmp_path / "hover.yaml"
    mission.write_text("name: short-hover\nframe: zup\nstart: {position_m: [1.0, -1.0, 2.0], yaw_deg: 45.0}\n"
                       "waypoints:\n  - {position_m: [1.0, -1.0, 2.0], hold_s: 0.6, yaw_deg: 0.0}\n")
    relays = []

    def interpose(plant_port, ctrl_port, run):
        r = Relay(("127.0.0.1", plant_port), ("127.0.0.1", ctrl_port),
                  *[LinkFaults(loss=0.03, duplicate=0.05, reorder=0.05, reorder_hold_s=0.002)] * 2, seed=4)
        stop = threading.Event()
        threading.Thread(target=r.run, args=(stop,), daemon=True).start()
        relays.append((r, stop))
        return f"127.0.0.1:{r.port_a}", f"127.0.0.1:{r.port_b}"

    common = dict(controller="SF-DOBC", clock="lockstep", wind="light", seed=3, lockstep_wait="block")
    try:
        fly_two_process(str(mission), run_dir=str(tmp_path / "relayed"), interpose=interpose, **common)
    finally:
        for r, stop in relays:
            stop.set()
    fly_two_process(str(mission), run_dir=str(tmp_path / "direct"), **common)
    st = relays[0][0].stats
    assert st["a_to_b"]["dropped"] + st["b_to_a"]["dropped"] > 0
    assert st["a_to_b"]["duplicated"] + st["b_to_a"]["duplicated"] > 0
    relayed, direct = read_groundtruth(tmp_path / "relayed" / "plant"), read_groundtruth(tmp_path / "direct" / "plant")
    assert len(relayed["time_s"]) == len(direct["time_s"]) == 301
    for k in direct:
        np.testing.assert_array_equal(relayed[k], direct[k], err_msg=k)
