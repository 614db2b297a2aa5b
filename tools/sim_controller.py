"""``armcal sim-controller``: run a cell's simulated controller standalone until Ctrl-C.

::

    armcal sim-controller --cell cell_config/cells/sim-edv6007.yaml
    armcal sim-controller --cell CELL.yaml --modbus 127.0.0.1:1502 --serial-link /tmp/armcal-tty
    mbpoll -m tcp -a 1 -0 -r 0 -c 6 -t 3:int -B -1 127.0.0.1 -p 1502   # read the joints (mdeg)
    armcal sim-controller --cell CELL.yaml --ur [--ur-ports 30004,30002,29999]   # a simulated UR

The simulated arm of the cell's ``simulation`` section is served over Modbus/TCP (the
default register map, or the cell's ``controller.map``) and/or a pseudo-terminal with the
line protocol (controllers/default-serial.yaml or the cell's ``controller.protocol``).
Without --modbus/--serial-link it serves what ``simulation.serve`` says at the cell's
``controller`` address. It binds to 127.0.0.1 unless --modbus names another address. With --ur
it serves a simulated Universal Robots controller instead (RTDE, script interface, dashboard;
always on 127.0.0.1), on UR's standard ports unless --ur-ports names others.
Docs: docs/drivers-controller.md.
"""

from __future__ import annotations

import argparse

from .common import command, run_command

MAX_DURATION_S = 1e7      # about four months
MAX_TIME_SCALE = 1e4
SIGNAL_POLL_S = 0.1
"""The longest the main thread blocks at a time while serving. The kernel may deliver Ctrl-C
or SIGTERM to any thread, and Python runs its handlers in the main thread only when that
thread next runs: a main thread blocked in one long wait would not stop until it ended."""


def _parser() -> argparse.ArgumentParser:
    p = command("sim-controller")
    p.add_argument("--cell", required=True, help="cell YAML with a `simulation` section")
    p.add_argument("--modbus", metavar="HOST:PORT",
                   help="serve Modbus/TCP here (port 0: a free one; default: the cell's controller "
                        "address, 127.0.0.1)")
    p.add_argument("--no-modbus", action="store_true", help="do not serve Modbus/TCP")
    p.add_argument("--serial-link", metavar="PATH",
                   help="also serve the line protocol on a pty and make PATH a symlink to it")
    p.add_argument("--ur", action="store_true",
                   help="serve a simulated Universal Robots controller (RTDE, script, dashboard) on 127.0.0.1")
    p.add_argument("--ur-ports", metavar="RTDE,SCRIPT,DASHBOARD",
                   help="its ports (default 30004,30002,29999; 0: a free one); implies --ur")
    p.add_argument("--time-scale", type=float, metavar="X",
                   help="simulated seconds per wall second (default: the cell's simulation.time_scale)")
    p.add_argument("--duration", type=float, metavar="S", help="stop by itself after S seconds")
    p.add_argument("--verbose", "-v", action="store_true", help="log every connection and command")
    return p


def _address(text: str) -> tuple[str, int]:
    from armcal.cell_config.errors import ConfigError

    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConfigError(f"--modbus {text!r}: expected HOST:PORT, e.g. 127.0.0.1:1502")
    return host, int(port)


def _ur_ports(text: str | None) -> tuple[int, int, int]:
    from armcal.cell_config.errors import ConfigError

    if text is None:
        return 30004, 30002, 29999
    parts = text.split(",")
    if len(parts) != 3 or not all(p.strip().isdigit() and 0 <= int(p) <= 65535 for p in parts):
        raise ConfigError(f"--ur-ports {text!r}: expected RTDE,SCRIPT,DASHBOARD ports in [0, 65535], "
                          f"e.g. 30004,30002,29999")
    rtde, script, dashboard = (int(p) for p in parts)
    nonzero = [p for p in (rtde, script, dashboard) if p]
    if len(set(nonzero)) != len(nonzero):
        raise ConfigError(f"--ur-ports {text!r}: the three ports must differ")
    return rtde, script, dashboard


def _check_serial_link(link, inputs) -> None:
    """--serial-link names a symlink to create (or an old one to replace): never a folder, an
    ordinary file or one of the inputs."""
    import os

    from armcal.cell_config.errors import InputDataError

    for inp in inputs:
        if os.path.abspath(link) == os.path.abspath(inp) or (
                link.exists() and not link.is_symlink() and os.path.samefile(link, inp)):
            raise InputDataError(f"--serial-link {link}: is the input {inp}; refusing to replace it")
    if link.is_symlink():
        return  # an old link (to an earlier pty): replaced
    if link.is_dir():
        raise InputDataError(f"--serial-link {link}: is a folder, expected the name of a link to create")
    if link.exists():
        raise InputDataError(f"--serial-link {link}: exists and is not a symbolic link; refusing to replace it")


def _run(args: argparse.Namespace) -> int:
    import logging
    import os
    from dataclasses import replace
    from pathlib import Path

    from armcal.cell_config import resolve
    from armcal.cell_config.errors import ConfigError, InputDataError
    from armcal.drivers.cell import parse_cell, read_cell_data
    from armcal.drivers.session.recorder import referenced_files
    from armcal.drivers.sim.world import SimulatedWorld
    from armcal.tools.common import check_number

    if args.verbose:                 # same as --log-level INFO (logging set up by run_command)
        logging.getLogger().setLevel(min(logging.getLogger().level, logging.INFO))
    # ranges: docs/inputs.md
    check_number("--duration", args.duration, 0.0, MAX_DURATION_S, unit="s")
    check_number("--time-scale", args.time_scale, 0.0, MAX_TIME_SCALE, lo_open=True)
    path = resolve(args.cell)
    data, source = read_cell_data(path)
    if not isinstance(data, dict) or not isinstance(data.get("simulation"), dict):
        raise ConfigError(f"{path}: simulation: missing (sim-controller needs a simulated cell)")
    cell = parse_cell(data, source)
    if args.serial_link is not None:
        _check_serial_link(Path(args.serial_link).expanduser(),
                           [path] + [Path(e["path"]) for e in referenced_files(dict(cell.data), cell.source).values()])
    if args.time_scale is not None and cell.simulation is not None:     # (it is: checked above)
        cell = replace(cell, simulation=replace(cell.simulation, time_scale=args.time_scale))
    world = SimulatedWorld.from_cell(cell)
    serve = world.settings["serve"]
    if args.ur or args.ur_ports is not None or (serve == "ur" and not (args.modbus or args.serial_link)):
        if args.modbus or args.serial_link:
            raise ConfigError("--ur serves a simulated UR controller alone: no --modbus or --serial-link with it")
        return _serve(cell, path, world, serve="ur", ur_ports=_ur_ports(args.ur_ports), duration=args.duration)
    host = port = None
    if args.modbus:
        host, port = _address(args.modbus)
    modbus_on = not args.no_modbus and (args.modbus is not None or serve in ("modbus", "both"))
    serial_on = args.serial_link is not None or serve in ("serial", "both")
    if not (modbus_on or serial_on):
        raise ConfigError("nothing to serve: give --modbus or --serial-link (or simulation.serve)")
    serve = "both" if modbus_on and serial_on else ("modbus" if modbus_on else "serial")
    if args.serial_link:
        parent = Path(args.serial_link).expanduser().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputDataError(f"--serial-link {args.serial_link}: cannot create folder {parent}: "
                                 f"{exc.strerror or exc}") from None
        if not os.access(parent, os.W_OK | os.X_OK):
            raise InputDataError(f"--serial-link {args.serial_link}: cannot write in folder {parent}")

    return _serve(cell, path, world, serve=serve, host=host, port=port, serial_link=args.serial_link,
                  duration=args.duration)


def _serve(cell, path, world, *, serve: str, host=None, port=None, serial_link=None, ur_ports=None,
           duration=None) -> int:
    """Start the servers, print where they listen, run until Ctrl-C, SIGTERM or ``duration``."""
    import signal
    import threading

    from armcal.drivers.sim.controller import start_sim_controller

    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        with start_sim_controller(cell, world=world, host=host, port=port, serve=serve,
                                  serial_link=serial_link, ur_ports=ur_ports) as sim:
            # Ctrl-C from here on stops the servers cleanly: a client may read the lines below and
            # signal before this thread, short of the interpreter lock, reaches the wait
            try:
                _announce(cell, path, world, sim)
                _wait_for(stop, duration)
            except KeyboardInterrupt:
                pass
    finally:
        signal.signal(signal.SIGTERM, previous)
    print("stopped", flush=True)
    return 0


def _wait_for(stop, duration: float | None) -> None:
    """Until ``stop`` (a threading.Event) is set or ``duration`` s have passed (None: no
    limit), in waits of at most SIGNAL_POLL_S."""
    import time

    deadline = None if duration is None else time.monotonic() + duration
    while not stop.wait(SIGNAL_POLL_S if deadline is None else min(SIGNAL_POLL_S, deadline - time.monotonic())):
        if deadline is not None and time.monotonic() >= deadline:
            return


def _announce(cell, path, world, sim) -> None:
    """Print where each server listens and where the arm stands (the lines scripts wait for)."""
    q = world.arm.read_joints_deg()
    print(f"simulated controller for {cell.name if cell.name is not None else path.stem} (Ctrl-C to stop)")
    if sim.modbus is not None:
        h, p = sim.modbus.address
        print(f"modbus: {h}:{p}  device id {sim.modbus.device_id}  map {sim.modbus.map.source}")
    if sim.serial is not None:
        print(f"serial: {sim.serial.pty_path}" + (f"  link {sim.serial.link}" if sim.serial.link else "")
              + f"  protocol {sim.serial.protocol.source}")
    if sim.ur is not None:
        for name, (h, p) in sim.ur.addresses.items():
            print(f"{name} {h}:{p}")
    print(f"joints: {' '.join(f'{v:.3f}' for v in q)} deg   time scale "
          f"{cell.simulation.time_scale:g}", flush=True)


def main(argv: list[str] | None = None) -> int:
    return run_command(_run, _parser(), argv)
