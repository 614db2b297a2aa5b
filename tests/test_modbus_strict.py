"""Strict Modbus on both ends (docs/reliability.md).

Server: unmapped tables and addresses answer ILLEGAL_ADDRESS (coils too), only the
configured unit id answers, a quantity outside 1..125 answers ILLEGAL_VALUE, unimplemented
function codes ILLEGAL_FUNCTION, and idle connections are closed. Raw frames are built here
on purpose: they are the malformed traffic a library client refuses to send.

Client: a reply with another function code is a ProtocolError, and a speed that the speed
register cannot hold (quantises to 0) is refused before anything is written.
"""

from __future__ import annotations

import socket
import struct
import threading

import numpy as np
import pytest
from pymodbus.client import ModbusTcpClient

from armcal.cell_config.errors import LimitViolation, ProtocolError
from armcal.drivers.controller.base import SafetyLimits
from armcal.drivers.controller.modbus_map import load_register_map
from armcal.drivers.controller.modbus_tcp import ModbusTcpController
from armcal.drivers.sim.arm import SimulatedArm
from armcal.drivers.sim.modbus_server import ModbusSimServer

ILLEGAL_FUNCTION, ILLEGAL_ADDRESS, ILLEGAL_VALUE = 1, 2, 3


@pytest.fixture
def rmap():
    return load_register_map("controllers/default-modbus.yaml")


@pytest.fixture
def server(edv6007, rmap):
    arm = SimulatedArm(edv6007.limits, time_scale=50.0, settle_time_s=0.05)
    with ModbusSimServer(arm, rmap, port=0, idle_timeout_s=0.4) as srv:
        yield srv


def _raw(server, pdu: bytes, unit: int = 1, tid: int = 7, timeout: float = 1.0) -> bytes | None:
    """Send one Modbus/TCP frame, return the reply's PDU (None: no answer in ``timeout``)."""
    with socket.create_connection(server.address, timeout=timeout) as s:
        s.sendall(struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu)
        try:
            head = s.recv(7)
        except TimeoutError:
            return None
        if len(head) < 7:
            return None
        rtid, _, length, runit = struct.unpack(">HHHB", head)
        assert rtid == tid and runit == unit
        body = b""
        while len(body) < length - 1:
            body += s.recv(length - 1 - len(body))
        return body


def _exception_code(reply: bytes, fc: int) -> int:
    assert reply[0] == fc | 0x80, f"expected an exception reply to {fc}, got {reply!r}"
    return reply[1]


@pytest.mark.parametrize("pdu, fc", [
    (struct.pack(">BHH", 1, 0, 8), 1),                 # read coils
    (struct.pack(">BHH", 2, 0, 8), 2),                 # read discrete inputs
    (struct.pack(">BHH", 5, 0, 0xFF00), 5),            # write single coil
    (struct.pack(">BHHBB", 15, 0, 8, 1, 0xFF), 15),    # write multiple coils
    (struct.pack(">BHH", 3, 50, 1), 3),                # holding register between fields
    (struct.pack(">BHH", 4, 200, 2), 4),               # input register beyond the map
    (struct.pack(">BHH", 6, 60, 1), 6),                # write a holding register the map lacks
])
def test_unmapped_tables_and_addresses_answer_illegal_address(server, pdu, fc):
    n_writes = len(server.writes)
    assert _exception_code(_raw(server, pdu), fc) == ILLEGAL_ADDRESS
    assert len(server.writes) == n_writes


@pytest.mark.parametrize("fc", [3, 4])
@pytest.mark.parametrize("count", [0, 126, 2000])
def test_quantity_out_of_range_answers_illegal_value(server, fc, count):
    assert _exception_code(_raw(server, struct.pack(">BHH", fc, 0 if fc == 4 else 100, count)), fc) == ILLEGAL_VALUE


def test_unimplemented_function_codes_answer_illegal_function(server):
    assert _exception_code(_raw(server, struct.pack(">BHHH", 22, 100, 0, 0xFFFF)), 22) == ILLEGAL_FUNCTION
    assert _exception_code(_raw(server, struct.pack(">BHH", 8, 0, 0)), 8) == ILLEGAL_FUNCTION
    assert not server.writes


def test_only_the_configured_unit_id_answers(server):
    ok = _raw(server, struct.pack(">BHH", 4, 0, 2), unit=1)
    assert ok[0] == 4 and ok[1] == 4
    for unit in (0, 2, 255):
        assert _raw(server, struct.pack(">BHH", 4, 0, 2), unit=unit, timeout=0.3) is None
    assert _raw(server, struct.pack(">BHH", 6, 121, 5), unit=2, timeout=0.3) is None
    assert not server.writes


def test_idle_connections_are_closed(server):
    # idle_timeout_s is 0.4 s; a server that never closed would make recv time out instead
    with socket.create_connection(server.address, timeout=30.0) as s:
        assert s.recv(1) == b""            # the server closed it
    c = ModbusTcpClient(server.address[0], port=server.address[1], timeout=1.0)   # and still serves new connections
    assert c.connect()
    assert not c.read_input_registers(0, count=2, device_id=1).isError()
    c.close()


def test_mapped_reads_and_writes_still_work(server, rmap):
    c = ModbusTcpClient(server.address[0], port=server.address[1], timeout=1.0)
    assert c.connect()
    hb = rmap.field("heartbeat")
    assert not c.write_registers(hb.address, [42], device_id=1).isError()
    rr = c.read_holding_registers(hb.address, count=1, device_id=1)
    assert rr.registers == [42]
    c.close()


# ------------------------------------------------------------------ the client


class _SwappingServer:
    """A TCP peer that answers every register read with the other read function code
    (3 <-> 4), well formed otherwise: a confused gateway or a stale answer."""

    def __init__(self):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(1)
        self.address = self.sock.getsockname()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        conn, _ = self.sock.accept()
        conn.settimeout(5.0)
        with conn:
            while True:
                head = conn.recv(7)
                if len(head) < 7:
                    return
                tid, _, length, unit = struct.unpack(">HHHB", head)
                body = conn.recv(length - 1)
                fc, _addr, count = struct.unpack(">BHH", body[:5])
                data = struct.pack(f">{count}H", *range(count))
                reply = struct.pack(">BB", 7 - fc, len(data)) + data
                conn.sendall(struct.pack(">HHHB", tid, 0, len(reply) + 1, unit) + reply)

    def close(self):
        self.sock.close()


def test_client_refuses_a_reply_with_another_function_code(edv6007, rmap):
    peer = _SwappingServer()
    try:
        c = ModbusTcpController(*peer.address, rmap, limits=SafetyLimits(edv6007.limits, 30.0, 45.0, 5.0),
                                timeout_s=1.0, retries=0, reconnect_attempts=0)
        c._open_link()
        with pytest.raises(ProtocolError, match="function code 3, expected 4"):
            c._raw_read_joints({})
    finally:
        peer.close()


def test_client_refuses_a_speed_that_quantises_to_zero(server, rmap, edv6007):
    limits = SafetyLimits(edv6007.limits, max_speed_deg_s=30.0, max_step_deg=45.0, move_timeout_s=5.0)
    with ModbusTcpController(*server.address, rmap, limits=limits, timeout_s=1.0) as c:
        before = list(server.writes)
        q = c.read_joints() + np.deg2rad([1.0, 0, 0, 0, 0, 0])
        with pytest.raises(LimitViolation, match="speed 0.001 deg/s is 0 in the speed register"):
            c.move_joints(q, speed_deg_s=0.001)
        command = rmap.field("command_seq").address
        assert not [w for w in server.writes[len(before):] if w[0] <= command < w[0] + len(w[1])]
        assert server.sim_command_count == 0
