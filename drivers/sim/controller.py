"""The simulated controller: one :class:`SimulatedWorld` served over Modbus/TCP and/or a pty,
or as a simulated Universal Robots controller (RTDE, script interface, dashboard).

This is what ``armcal sim-controller`` runs standalone and what ``armcal run`` starts
in-process for a simulated cell::

    cell = load_cell("cells/sim-edv6007.yaml")     # armcal.drivers.cell
    with start_sim_controller(cell, port=0) as sim:
        live_cell = sim.controller_cell(cell)     # controller host/port (or device) = actual
        ctrl = open_controller(live_cell)         # armcal.drivers.cell
        ...
        sim.world.T_board_cam()                   # for the simulated camera

Every server drives the same arm, so a client on the pty sees the moves made over Modbus.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TYPE_CHECKING

from armcal.cell_config.cell import Cell

from .world import SimulatedWorld

if TYPE_CHECKING:
    from .modbus_server import ModbusSimServer
    from .serial_server import SerialSimServer
    from .ur_server import URSimServer

UR_PORT_KEYS = ("rtde_port", "script_port", "dashboard_port")

log = logging.getLogger(__name__)


class SimulatedController:
    """Servers for one simulated world; a context manager that stops them on exit.

    Args:
        world: the simulated cell.
        modbus: (host, port) to serve Modbus/TCP on (port 0: a free port), or None.
        register_map: the map to serve (default: the shipped default map).
        serial: serve the default (or ``line_protocol``) line protocol on a new pty.
        serial_link: path of a symlink to create to the pty's device (implies serial).
        line_protocol: a LineProtocol (default: the shipped default-serial.yaml).
        ur: (rtde, script, dashboard) ports to serve the simulated UR controller on, always
            on 127.0.0.1 (0: a free port), or None.
    """

    def __init__(self, world: SimulatedWorld, *, modbus: tuple[str, int] | None = ("127.0.0.1", 0),
                 register_map=None, device_id: int | None = None, serial: bool = False,
                 serial_link: str | Path | None = None, line_protocol=None,
                 ur: tuple[int, int, int] | None = None):
        self.world = world
        self.arm = world.arm
        self.modbus: ModbusSimServer | None = None
        self.serial: SerialSimServer | None = None
        self.ur: URSimServer | None = None
        self._ur_ports = ur
        self._modbus_args = modbus
        self._register_map = register_map
        self._device_id = device_id
        self._serial = serial or serial_link is not None
        self._serial_link = serial_link
        self._line_protocol = line_protocol

    def start(self) -> SimulatedController:
        try:
            if self._modbus_args is not None and self.modbus is None:
                from armcal.drivers.controller.modbus_map import load_register_map

                from .modbus_server import ModbusSimServer

                rmap = self._register_map or load_register_map("controllers/default-modbus.yaml")
                host, port = self._modbus_args
                self.modbus = ModbusSimServer(self.arm, rmap, host=host, port=port, device_id=self._device_id,
                                              watchdog_s=self.world.settings.get("watchdog_s", 0.0)).start()
            if self._serial and self.serial is None:
                from armcal.drivers.controller.line_protocol import load_line_protocol

                from .serial_server import SerialSimServer

                proto = self._line_protocol or load_line_protocol("controllers/default-serial.yaml")
                self.serial = SerialSimServer(self.arm, proto, link=self._serial_link).start()
            if self._ur_ports is not None and self.ur is None:
                from .ur_server import URSimServer

                rtde, script, dashboard = self._ur_ports
                self.ur = URSimServer(self.arm, rtde_port=rtde, script_port=script, dashboard_port=dashboard).start()
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        """Stop every server (idempotent)."""
        for name in ("modbus", "serial", "ur"):
            server = getattr(self, name)
            if server is not None:
                server.close()
                setattr(self, name, None)

    def __enter__(self) -> SimulatedController:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def modbus_address(self) -> tuple[str, int] | None:
        return None if self.modbus is None else self.modbus.address

    @property
    def serial_device(self) -> str | None:
        """The path a client opens: the symlink if one was asked for, else the pty device."""
        return None if self.serial is None else self.serial.device

    def controller_cell(self, cell: Cell) -> Cell:
        """``cell`` with its controller section pointing at the servers actually running."""
        section = cell.controller
        if section is None:      # nothing to point: the caller refuses a cell that names no controller
            return cell
        if section.backend == "modbus_tcp" and self.modbus is not None:
            host, port = self.modbus.address
            section = section.with_options(host=host, port=port)
        elif section.backend == "serial" and self.serial is not None:
            section = section.with_options(device=self.serial.device)
        elif section.backend == "ur" and self.ur is not None:
            ports = [port for _, port in self.ur.addresses.values()]
            section = section.with_options(host=self.ur.host, **dict(zip(UR_PORT_KEYS, ports, strict=True)))
        return cell.with_controller(section)

    def sim_drop_connection(self) -> None:
        """Drop every client link (Modbus connections closed; the pty hung up and re-created)."""
        if self.modbus is not None:
            self.modbus.sim_drop_connection()
        if self.serial is not None:
            self.serial.sim_drop_connection()
        if self.ur is not None:
            self.ur.sim_drop_connection()


def start_sim_controller(cell: Cell, *, robot=None, layout=None, world: SimulatedWorld | None = None,
                         host: str | None = None, port: int | None = None, serial_link: str | Path | None = None,
                         serve: str | None = None, clock=None,
                         ur_ports: tuple[int, int, int] | None = None) -> SimulatedController:
    """Build the world of a simulated cell and start its servers; returns the running controller.

    What is served follows ``simulation.serve`` (modbus, serial, both or ur) unless ``serve``
    says otherwise. The simulated UR listens on 127.0.0.1 at ``ur_ports`` (rtde, script,
    dashboard), default the cell's ``controller`` ports when its backend is ur (0: a free
    one), else UR's standard 30004, 30002, 29999. Modbus listens on ``host`` (default
    127.0.0.1, whatever the cell says) and ``port`` (default: the cell's ``controller.port``
    when its backend is modbus_tcp, else 0 = a free port); the map is the cell's
    ``controller.map`` when given. ``world`` skips building the world. Use
    :meth:`SimulatedController.controller_cell` to point a client at it.
    """
    if world is None:
        world = SimulatedWorld.from_cell(cell, robot=robot, layout=layout, clock=clock)
    serve = serve or world.settings.get("serve", "modbus")
    ctrl = cell.controller
    backend = ctrl.backend if ctrl is not None else None
    options = ctrl.options if ctrl is not None else {}
    given = ctrl.given_keys if ctrl is not None else frozenset()
    register_map = options.get("register_map") if backend == "modbus_tcp" else None
    device_id = options.get("device_id") if backend == "modbus_tcp" else None
    host = host or "127.0.0.1"           # loopback unless the caller says otherwise
    if port is None:
        port = options["port"] if backend == "modbus_tcp" and "port" in given else 0
    # the cell's own line protocol when it names one (the simulator's default otherwise)
    line_protocol = options["protocol"] if backend == "serial" and "protocol" in given else None
    if serve == "ur" and ur_ports is None:
        defaults = (30004, 30002, 29999)
        rtde, script, dashboard = (options[k] if backend == "ur" else d
                                   for k, d in zip(UR_PORT_KEYS, defaults, strict=True))
        ur_ports = (rtde, script, dashboard)
    sim = SimulatedController(world, modbus=(host, port) if serve in ("modbus", "both") else None,
                              register_map=register_map, device_id=device_id,
                              serial=serve in ("serial", "both") or serial_link is not None,
                              serial_link=serial_link, line_protocol=line_protocol,
                              ur=ur_ports if serve == "ur" else None)
    return sim.start()
