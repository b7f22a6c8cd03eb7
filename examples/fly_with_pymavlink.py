"""Fly sitl-plant without this project's controller, with pymavlink only (docs/protocol.md): it starts the plant
(lockstep, no wind, 5 s) and answers each frame with SET_ACTUATOR_CONTROL_TARGET, climbing from 2 m to 3 m.

    python examples/fly_with_pymavlink.py [LOG_DIR [PLANT_PORT CONTROLLER_PORT]]
"""
import os
import subprocess
import sys

os.environ["MAVLINK20"] = "1"                           # ODOMETRY and the answer are MAVLink 2 messages
from pymavlink import mavutil  # noqa: E402

log_dir, plant_port, ctrl_port = (sys.argv[1:] + ["runs/pymavlink", "14561", "14541"][len(sys.argv) - 1:])[:3]
M, G, MAX_THRUST_N, KP, KD, TARGET_D = 0.6, 9.81, 14.715, 2.0, 3.0, -3.0    # vehicle.yaml; target 3 m up (NED)


def main() -> int:
    link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ctrl_port}", source_system=2, source_component=191)
    plant = subprocess.Popen([sys.executable, "-m", "sitl_plant.cli", "--duration-s", "5", "--wind", "none",
                              "--listen-port", plant_port, "--controller-address", f"127.0.0.1:{ctrl_port}",
                              "--log-dir", log_dir])
    down_m = 0.0
    while plant.poll() is None:
        msg = link.recv_match(type="ODOMETRY", blocking=True, timeout=0.5)   # a frame: HIGHRES_IMU + ODOMETRY
        if msg is None:
            continue
        down_m = msg.z
        thrust_n = M * (G + KP * (msg.z - TARGET_D) + KD * msg.vz)            # below the target: more thrust
        link.mav.set_actuator_control_target_send(msg.time_usec, 0, 1, 1,     # group 0, the plant's ids
                                                  [0.0, 0.0, 0.0, thrust_n / MAX_THRUST_N, 0.0, 0.0, 0.0, 0.0])
    print(f"plant exited {plant.returncode}; altitude {-down_m:.3f} m")
    return plant.returncode


if __name__ == "__main__":
    sys.exit(main())
