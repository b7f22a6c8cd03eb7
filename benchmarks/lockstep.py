"""Two-process speed: the bare pymavlink UDP ping-pong ceiling, lockstep throughput, real-time latency.

Prints, in one run:
  1. the ping-pong rate between two processes (one datagram holding HIGHRES_IMU + ODOMETRY out, as the plant
     sends a frame, one SET_ACTUATOR_CONTROL_TARGET back, pymavlink pack/parse on both sides), measured three ways: both on one CPU
     sleeping in recv, on the scheduler's choice of CPUs sleeping, and on two CPUs polling the socket (what
     `sitl-mission fly` does in lockstep with two CPUs); the fastest is the ceiling for any lockstep loop;
  1b. the bare UDP round trip (no MAVLink) the same ways: what a hand-over between the two processes costs;
  2. the lockstep steps per second of the 31 s square (500 Hz frames, 1 kHz physics) flown by sitl-plant and
     offboard-ctrl (`sitl-mission fly`), from the plant's summary (its loop only, start-up excluded);
  3. their ratio and the real-time factor (targets: >= 8x real time, >= 0.5 of the ceiling);
  4. a real-time run: telemetry-to-setpoint latency median and p99 (target p99 <= 1 ms) and missed frames.
  With --signing, each lockstep flight is flown unsigned and signed (MAVLink 2 signing, fly's default) and both
  figures are printed side by side (target: signed also >= 8x real time).
Run: python benchmarks/lockstep.py [--controller SF-iDOBC] [--realtime-mission square] [--lockstep-wait auto]
     [--repeat N] [--signing]
"""
from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing as mp
import os
import socket
import tempfile
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from mission.launcher import fly_two_process
from vehicle_interface.signing import cost_per_frame_us


def _receiver(sock, poll: bool):
    """recvfrom that sleeps in the kernel, or (poll) a non-blocking socket polled until a datagram is there."""
    if not poll:
        return sock.recvfrom

    def recvfrom(size):
        while True:
            try:
                return sock.recvfrom(size)
            except BlockingIOError:
                pass
    sock.setblocking(False)
    return recvfrom


def _echo_socket(port_queue, cpu, poll):
    """The echo side's bound socket (its port sent back through port_queue) and its receive function."""
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port_queue.put(sock.getsockname()[1])
    return sock, _receiver(sock, poll)


def _echo(port_queue, n, cpu, poll):
    sock, recvfrom = _echo_socket(port_queue, cpu, poll)
    mav = mavlink.MAVLink(None, srcSystem=2, srcComponent=191)
    got = 0
    while got < n:
        data, addr = recvfrom(4096)
        for msg in mav.parse_buffer(data) or []:
            if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_ODOMETRY:
                reply = mavlink.MAVLink_set_actuator_control_target_message(
                    msg.time_usec, 0, 1, 1, [0.0, 0.0, 0.0, 0.4, 0.0, 0.0, 0.0, 0.0])
                sock.sendto(reply.pack(mav), addr)
                got += 1


def _bare_echo(port_queue, n, cpu, poll):
    sock, recvfrom = _echo_socket(port_queue, cpu, poll)
    for _ in range(n):
        data, addr = recvfrom(4096)
        sock.sendto(data[:40], addr)


@contextlib.contextmanager
def _against(echo, n, cpu, peer_cpu, poll):
    """An echo process (`echo`, on peer_cpu) and this process on `cpu` for the block: yields (socket, its
    receive function, the echo's address); affinity restored and the echo joined afterwards."""
    q = mp.Queue()
    peer = mp.Process(target=echo, args=(q, n, peer_cpu, poll), daemon=True)
    peer.start()
    port = q.get()
    old = os.sched_getaffinity(0)
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        yield sock, _receiver(sock, poll), ("127.0.0.1", port)
    finally:
        os.sched_setaffinity(0, old)
        peer.join(timeout=5)
        sock.close()


def bare_round_trip_us(n: int = 20000, cpu: int | None = None, peer_cpu: int | None = None,
                       poll: bool = False) -> float:
    """Microseconds per UDP round trip with no MAVLink at all (330 bytes out, 40 back): the hand-over alone."""
    with _against(_bare_echo, n, cpu, peer_cpu, poll) as (sock, recvfrom, addr):
        data = bytes(330)
        t0 = time.perf_counter()
        for _ in range(n):
            sock.sendto(data, addr)
            recvfrom(4096)
        return 1e6 * (time.perf_counter() - t0) / n


def ping_pong(n: int = 20000, cpu: int | None = None, peer_cpu: int | None = None, poll: bool = False) -> float:
    """Round trips per second between two processes with pymavlink on both ends: this one on `cpu`, the echo on
    `peer_cpu` (None: the scheduler's choice); `poll`: both poll their socket instead of sleeping in recv."""
    with _against(_echo, n, cpu, peer_cpu, poll) as (sock, recvfrom, addr):
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        nan = float("nan")
        t0 = time.perf_counter()
        for i in range(n):
            imu = mavlink.MAVLink_highres_imu_message(i, 0, 0, -9.81, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 63, 0)
            odo = mavlink.MAVLink_odometry_message(i, 1, 1, 0, 0, -2, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, [nan] * 21,
                                                   [nan] * 21, 0, 0, 0)
            sock.sendto(imu.pack(mav) + odo.pack(mav), addr)
            while True:
                data, _ = recvfrom(4096)
                if any(m.get_msgId() == mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET
                       for m in mav.parse_buffer(data) or []):
                    break
        return n / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default="SF-iDOBC")
    ap.add_argument("--wind", default="light")
    ap.add_argument("--realtime-mission", default="square")
    ap.add_argument("--lockstep-wait", choices=("auto", "spin", "block"), default="auto",
                    help="as sitl-mission fly --lockstep-wait (auto: spin with two CPUs)")
    ap.add_argument("--repeat", type=int, default=1, help="ceiling + lockstep flight pairs (default 1)")
    ap.add_argument("--signing", action="store_true",
                    help="also fly each lockstep square signed and print both figures (default: unsigned only)")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")

    cpus = sorted(os.sched_getaffinity(0))
    bare = {"one CPU sleeping": bare_round_trip_us(cpu=cpus[0], peer_cpu=cpus[0])}
    if len(cpus) >= 2:
        bare["two CPUs sleeping"] = bare_round_trip_us(cpu=cpus[1], peer_cpu=cpus[0])
        bare["two CPUs polling"] = bare_round_trip_us(cpu=cpus[1], peer_cpu=cpus[0], poll=True)
    print("bare UDP round trip, no MAVLink (the hand-over alone): "
          + ", ".join(f"{k} {v:.1f} us" for k, v in bare.items()))
    if args.signing:
        cost = min((cost_per_frame_us(5000) for _ in range(5)), key=lambda c: c["sign_us"] + c["verify_us"])
        print(f"signing cost per lockstep frame (frame + answer, in-process, best of 5): sign {cost['sign_us']:.1f} "
              f"us, verify {cost['verify_us']:.1f} us")
    ratios = []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeat):
            # the ceiling is measured right before each flight: the shared machine's speed drifts
            ways = {"both on one CPU": ping_pong(cpu=cpus[0], peer_cpu=cpus[0]), "scheduler's choice": ping_pong()}
            if len(cpus) >= 2:
                ways["two CPUs polling"] = ping_pong(cpu=cpus[1], peer_cpu=cpus[0], poll=True)
            ceiling = max(ways.values())
            print(f"ping-pong ceiling (pymavlink, two processes, UDP loopback): {ceiling:8.0f} round trips/s (the "
                  f"fastest of: " + ", ".join(f"{k} {v:.0f}" for k, v in ways.items()) + ")")
            steps = {}
            for signing in ((False, True) if args.signing else (False,)):
                res = fly_two_process("square", args.controller, "lockstep", args.wind, None, 1,
                                      f"{tmp}/ls{rep}{'s' if signing else ''}", lockstep_wait=args.lockstep_wait,
                                      signing=signing)
                s = json.loads((Path(res["logs"]["run"]) / "plant" / "summary.json").read_text())
                steps[signing] = (s["frames"] / s["wall_time_s"], s["real_time_factor"])
                if not signing:
                    ratios.append(steps[False][0] / ceiling)
                print(f"lockstep square ({args.controller}, {s['frames']} frames, 500 Hz / 1 kHz, "
                      f"{res['placement']['wait']}, {'signed' if signing else 'unsigned'}): {steps[signing][0]:8.0f} "
                      f"steps/s, real-time factor {s['real_time_factor']:.1f}x, ratio to ceiling "
                      f"{steps[signing][0] / ceiling:.2f} (launcher wall time incl. start-up and k-means training "
                      f"{res['wall_time_s']:.1f} s)")
            if args.signing:
                (u, ur), (g, gr) = steps[False], steps[True]
                print(f"signing: unsigned {u:.0f} steps/s ({ur:.1f}x real time) | signed {g:.0f} steps/s "
                      f"({gr:.1f}x real time, {100 * (g / u - 1):+.1f} %; target >= 8x)")
        if args.repeat > 1:
            ratios.sort()
            print(f"ratio to ceiling over {args.repeat} repeats: median {ratios[len(ratios) // 2]:.2f}, "
                  f"min {ratios[0]:.2f}, max {ratios[-1]:.2f}, {sum(r >= 0.5 for r in ratios)} of {args.repeat} "
                  f">= 0.5")
        rt = fly_two_process(args.realtime_mission, args.controller, "realtime", args.wind, None, 1, f"{tmp}/rt",
                             signing=False)
        r = json.loads((Path(rt["logs"]["run"]) / "plant" / "summary.json").read_text())
        lat = r["latency_ms"]
        print(f"realtime {args.realtime_mission}: latency median {lat['median']:.3f} ms, p99 {lat['p99']:.3f} ms, "
              f"max {lat['max']:.3f} ms; missed frames {r['missed_frames']} of {r['frames']}; IAE "
              + ", ".join(f"{k} {v:.3f}" for k, v in rt["iae"].items()))


if __name__ == "__main__":
    main()
