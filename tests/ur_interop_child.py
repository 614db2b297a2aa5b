"""The other side of tests/test_interop_ur.py, run in its own process (in a fresh network
namespace when the test can make one): it starts ``armcal sim-controller --ur`` on UR's
standard ports, reads it with the third-party ur-rtde client (``rtde_receive``,
``dashboard_client``) and with armcal's ``ur`` backend, and prints what each saw as one JSON
line. ur-rtde's RTDEReceiveInterface connects to port 30004 only, and holds the GIL while it
does: the simulated controller must be another process.

    python tests/ur_interop_child.py CELL.yaml [--lo-up]
"""

from __future__ import annotations

import fcntl
import json
import signal
import socket
import struct
import subprocess
import sys

import numpy as np

STANDARD = {"rtde": 30004, "script": 30002, "dashboard": 29999}
READ = ["timestamp", "actual_q", "target_q", "robot_mode", "safety_mode", "safety_status_bits", "runtime_state",
        "speed_scaling"]
"""What ur-rtde reads (it parses no ``safety_status`` field: it would misalign the rest)."""
TARGET_DEG = [10.123456789012, -20.987654321098, 30.000000000001, -0.5, 45.25, -60.0625]


def lo_up() -> None:
    """Bring up the loopback interface of a new network namespace (ioctl SIOCSIFFLAGS)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        fcntl.ioctl(s, 0x8914, struct.pack("16sH14x", b"lo", 0x1 | 0x8 | 0x40))   # UP | LOOPBACK | RUNNING


def start_sim(cell: str) -> subprocess.Popen:
    # stopped with SIGINT below: as a terminal delivers it, whatever this process was started with
    proc = subprocess.Popen([sys.executable, "-m", "armcal.tools.cli", "sim-controller", "--cell", cell, "--ur",
                             "--duration", "120"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    seen = set()
    assert proc.stdout is not None
    for line in proc.stdout:
        name = line.split(" ", 1)[0]
        if name in STANDARD and line.strip() == f"{name} 127.0.0.1:{STANDARD[name]}":
            seen.add(name)
        if line.startswith("joints:"):
            break
    if seen != set(STANDARD):
        proc.kill()
        raise SystemExit(f"sim-controller did not serve the standard ports: {proc.communicate()[1][-2000:]}")
    return proc


def third_party(out: dict) -> None:
    import dashboard_client
    import rtde_receive

    r = rtde_receive.RTDEReceiveInterface("127.0.0.1", 500.0, READ)
    out["ur_rtde"] = {"actual_q_deg": np.rad2deg(r.getActualQ()).tolist(),
                      "target_q_deg": np.rad2deg(r.getTargetQ()).tolist(), "robot_mode": r.getRobotMode(),
                      "safety_mode": r.getSafetyMode(), "safety_status_bits": r.getSafetyStatusBits(),
                      "runtime_state": r.getRuntimeState(),
                      "speed_scaling": r.getSpeedScaling(), "timestamp": r.getTimestamp()}
    r.disconnect()
    d = dashboard_client.DashboardClient("127.0.0.1", STANDARD["dashboard"])
    d.connect()
    out["dashboard"] = {"remote": d.isInRemoteControl(), "robotmode": d.robotmode(),
                        "safetystatus": d.safetystatus(), "polyscope": d.polyscopeVersion()}
    d.disconnect()


def unknown_field(out: dict) -> None:
    import rtde_receive

    try:
        rtde_receive.RTDEReceiveInterface("127.0.0.1", 500.0, ["actual_q", "bogus_field"])
        out["unknown_field"] = "accepted"
    except Exception as exc:        # what ur-rtde raises is its own: record its text
        out["unknown_field"] = f"{type(exc).__name__}: {exc}"


def armcal_backend(cell: str, out: dict) -> None:
    from armcal.drivers.cell import open_controller, parse_cell, read_cell_data

    cell_dict, source = read_cell_data(cell)
    cell_dict["controller"].update({"rtde_port": 30004, "script_port": 30002, "dashboard_port": 29999})
    with open_controller(parse_cell(cell_dict, source)) as c:
        out["armcal_start_deg"] = np.rad2deg(c.read_joints()).tolist()
        c.move_joints(np.deg2rad(TARGET_DEG), speed_fraction=1.0)
        c.wait_in_position()
        out["armcal_after_move_deg"] = np.rad2deg(c.read_joints()).tolist()


def main() -> int:
    cell = sys.argv[1]
    if "--lo-up" in sys.argv:
        lo_up()
    from armcal.drivers.sim.world import SimulatedWorld

    out: dict = {"expected_start_deg": SimulatedWorld.from_cell_file(cell).arm.read_joints_deg().tolist(),
                 "target_deg": TARGET_DEG}
    sim = start_sim(cell)
    try:
        third_party(out)
        unknown_field(out)
        out["ur_rtde_start"] = out.pop("ur_rtde")
        armcal_backend(cell, out)
        third_party(out)
        out["ur_rtde_after_move"] = out.pop("ur_rtde")
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            _, err = sim.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            sim.kill()
            _, err = sim.communicate()
        out["sim_returncode"] = sim.returncode
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
