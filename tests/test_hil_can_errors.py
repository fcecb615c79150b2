"""CAN error frames decoded as linux/can/error.h defines them, and how bus logs keep them.

The frames are built here from the header's numbers (written out, not taken
from the module under test), as python-can's SocketCAN interface delivers
them: ``is_error_frame=True``, the error class in ``arbitration_id``, 8 data bytes.
"""

from __future__ import annotations

import can
import pytest

from handpipe.hil.bus import BusMonitor
from handpipe.hil.protocols.can_errors import Severity, decode_error_frame, decode_message, from_bus_state


def _frame(cls: int, data=(0,) * 8) -> can.Message:
    return can.Message(arbitration_id=cls, is_extended_id=False, is_error_frame=True, dlc=8, data=bytes(data))


# error.h: CAN_ERR_CRTL 0x004 with data[1]: RX_WARNING 0x04, TX_WARNING 0x08, RX_PASSIVE 0x10, TX_PASSIVE 0x20,
# ACTIVE 0x40, RX_OVERFLOW 0x01; CAN_ERR_BUSOFF 0x040; CAN_ERR_RESTARTED 0x100; CAN_ERR_ACK 0x020;
# CAN_ERR_PROT 0x008 (data[2] type, data[3] location); CAN_ERR_BUSERROR 0x080; CAN_ERR_CNT 0x200 (data[6] TX, data[7] RX).
CASES = [
    (0x004, [0, 0x10, 0, 0, 0, 0, 0, 0], Severity.ERROR_PASSIVE, ["RX error passive"]),
    (0x004, [0, 0x20, 0, 0, 0, 0, 0, 0], Severity.ERROR_PASSIVE, ["TX error passive"]),
    (0x004, [0, 0x04, 0, 0, 0, 0, 0, 0], Severity.WARNING, ["RX warning"]),
    (0x004, [0, 0x08, 0, 0, 0, 0, 0, 0], Severity.WARNING, ["TX warning"]),
    (0x004, [0, 0x28, 0, 0, 0, 0, 0, 0], Severity.ERROR_PASSIVE, ["TX error passive", "TX warning"]),
    (0x004, [0, 0x40, 0, 0, 0, 0, 0, 0], Severity.OTHER, ["back to error active"]),
    (0x004, [0, 0x01, 0, 0, 0, 0, 0, 0], Severity.OTHER, ["RX buffer overflow"]),
    (0x040, [0] * 8, Severity.BUS_OFF, ["bus off"]),
    (0x044, [0, 0x20, 0, 0, 0, 0, 0, 0], Severity.BUS_OFF, ["bus off", "TX error passive"]),
    (0x100, [0] * 8, Severity.OTHER, ["controller restarted"]),
    (0x020, [0] * 8, Severity.OTHER, ["no ACK"]),
    (0x088, [0, 0, 0x04, 0x0A, 0, 0, 0, 0], Severity.OTHER, ["bus error", "protocol violation (stuff) at data"]),
    (0x0A8, [0, 0, 0x80, 0x19, 0, 0, 0, 0], Severity.OTHER, ["no ACK", "on transmission", "ACK slot"]),
    (0x002, [17, 0, 0, 0, 0, 0, 0, 0], Severity.OTHER, ["lost arbitration at bit 17"]),
    (0x010, [0, 0, 0, 0, 0x04, 0, 0, 0], Severity.OTHER, ["transceiver: CANH no wire"]),
    # The counters alone: above 127 is error passive (ISO 11898-1), whatever else the frame says.
    (0x288, [0, 0, 0x01, 0, 0, 0, 130, 5], Severity.ERROR_PASSIVE, ["error counters TX 130, RX 5"]),
    (0x288, [0, 0, 0x01, 0, 0, 0, 12, 127], Severity.OTHER, ["error counters TX 12, RX 127"]),
]


@pytest.mark.parametrize("cls,data,severity,words", CASES)
def test_error_frames_decode_as_error_h_says(cls, data, severity, words):
    t = decode_message(_frame(cls, data))
    assert t.severity is severity, t
    for w in words:
        assert w in t.description, (w, t.description)
    assert t.severity.stops_run == (severity in (Severity.ERROR_PASSIVE, Severity.BUS_OFF))
    if cls & 0x200:
        assert (t.tx_errors, t.rx_errors) == (data[6], data[7])
    else:
        assert t.tx_errors is None and t.rx_errors is None


def test_short_and_odd_frames():
    # A bus-off frame with no data, and an error frame whose class is 0 or has bits error.h does not define.
    assert decode_error_frame(0x040, b"").severity is Severity.BUS_OFF
    assert decode_error_frame(0x004, b"").description == "controller: unspecified problem"
    assert decode_error_frame(0, b"").description == "error frame without a class"
    assert "unknown class bits 0x400" in decode_error_frame(0x400, bytes(8)).description
    # The ERR flag itself (0x20000000) is not a class bit: python-can strips it, a raw can_id may carry it.
    assert decode_error_frame(0x20000040, bytes(8)).severity is Severity.BUS_OFF


def test_only_error_frames_and_only_socketcan_layout_is_decoded():
    with pytest.raises(ValueError, match="not an error frame"):
        decode_message(can.Message(arbitration_id=0x040, data=bytes(8), is_extended_id=False))
    # Another interface's error frame with id 0x40 is not a bus off: its class is not known.
    t = decode_message(_frame(0x040), socketcan_layout=False)
    assert t.severity is Severity.OTHER and "does not report its class" in t.description


def test_bus_states():
    assert from_bus_state(can.BusState.ACTIVE) is None and from_bus_state(None) is None
    assert from_bus_state(can.BusState.PASSIVE).severity is Severity.ERROR_PASSIVE
    assert from_bus_state(can.BusState.ERROR).severity is Severity.BUS_OFF


def test_monitor_counts_frames_and_keeps_the_first_stop():
    m = BusMonitor(keep=3)
    for _ in range(4):
        m(_frame(0x004, [0, 0x04] + [0] * 6))  # warnings: counted, no stop
    m(can.Message(arbitration_id=0x040, data=bytes(8), is_extended_id=False))  # an ordinary frame with id 0x40
    assert m.stop_report() is None
    m(_frame(0x004, [0, 0x10] + [0] * 6))
    m(_frame(0x040))
    d = m.as_dict()
    assert (d["warning"], d["error_passive"], d["bus_off"], d["other"], d["send_failures"]) == (4, 1, 1, 0, 0)
    assert len(d["first"]) == 3  # kept: the first three, all warnings
    assert m.stop_report()["kind"] == "error_passive" and m.stop_report()["can_id"] == "0x004"



def test_monitor_reports_a_bus_state_once_and_failed_sends():
    class Bus:
        state = can.BusState.ACTIVE

    b, m = Bus(), BusMonitor()
    m.poll(b)
    assert m.stop_report() is None
    b.state = can.BusState.PASSIVE
    m.poll(b)
    m.poll(b)
    assert m.as_dict()["error_passive"] == 1 and m.stop_report()["source"] == "bus state"
    m.send_failed(can.CanOperationError("Transmit buffer full"))
    assert m.as_dict()["send_failures"] == 1


@pytest.mark.parametrize("suffix", [".blf", ".csv"])
def test_error_frames_read_back_from_a_log(tmp_path, suffix):
    """BLF (and CSV) keep an error frame's class and data: the log decodes as the live frame did."""
    frames = [_frame(0x004, [0, 0x20] + [0] * 6), _frame(0x040), _frame(0x288, [0, 0, 1, 0, 0, 0, 130, 5])]
    ordinary = can.Message(arbitration_id=0x181, data=b"\x27\x06\0\0\0\0", is_extended_id=False)
    with can.Logger(str(tmp_path / f"bus{suffix}")) as log:
        for i, f in enumerate(frames + [ordinary]):
            f.timestamp = 1000.0 + i
            log(f)
    reader = {".blf": can.BLFReader, ".csv": can.CSVReader}[suffix]
    back = list(reader(str(tmp_path / f"bus{suffix}")))
    assert len(back) == 4 and [m.is_error_frame for m in back] == [True, True, True, False]
    for live, logged in zip(frames, back):
        assert logged.arbitration_id == live.arbitration_id and bytes(logged.data) == bytes(live.data)
        assert decode_message(logged) == decode_message(live)
    assert back[3].arbitration_id == 0x181 and bytes(back[3].data) == bytes(ordinary.data)


@pytest.mark.parametrize("suffix,kept", [(".asc", 1), (".log", 1), (".trc", 0)])
def test_text_logs_lose_an_error_frames_class(tmp_path, suffix, kept):
    """python-can 4.6's ASC writer keeps neither id nor data of an error frame, its candump reader drops
    them (the writer replaces the class with CAN_ERR_BUSERROR), its TRC writer skips error frames:
    with those logs, hil.json's "bus" reports are the record."""
    with can.Logger(str(tmp_path / f"bus{suffix}")) as log:
        f = _frame(0x004, [0, 0x20] + [0] * 6)
        f.timestamp = 1000.0
        log(f)
    back = [m for m in can.LogReader(str(tmp_path / f"bus{suffix}")) if m.is_error_frame]
    assert len(back) == kept
    assert all(decode_message(m).severity is not Severity.ERROR_PASSIVE for m in back)


def test_no_echo_never_drops_an_error_frame():
    """udp_multicast's own-frame filter drops identifiers this side sent; an error frame's identifier is its
    class (CAN_ERR_BUSERROR is 0x080, the SYNC's) and must get through."""
    import uuid

    from handpipe.hil.bus import NoEcho

    channel = f"noecho-{uuid.uuid4().hex}"
    bus, other = NoEcho(can.Bus(interface="virtual", channel=channel)).bus, can.Bus(interface="virtual", channel=channel)
    try:
        bus.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))  # a SYNC
        assert other.recv(1.0).arbitration_id == 0x080
        other.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))  # as if our own, echoed
        other.send(_frame(0x080))  # CAN_ERR_BUSERROR alone
        got = bus.recv(1.0)
        assert got is not None and got.is_error_frame and got.arbitration_id == 0x080
        assert bus.recv(0.05) is None
    finally:
        bus.shutdown()
        other.shutdown()
