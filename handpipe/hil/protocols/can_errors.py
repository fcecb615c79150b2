"""What a CAN controller's trouble reports mean: error frames (SocketCAN layout) and python-can bus states.

Pure functions, no bus. SocketCAN reports a controller's trouble as error
frames (python-can: ``Message.is_error_frame``): the error class is a bit set
in the identifier, details are in the data bytes, as defined in the kernel's
``linux/can/error.h`` (values below are that header's). python-can's SocketCAN
interface keeps the class bits in ``arbitration_id`` (they fit in 11 bits);
BLF logs keep them too. Other interfaces (Kvaser, PCAN, Vector...) deliver
error frames whose identifier and data mean something else: decode those with
``socketcan_layout=False``, which never guesses a class.

Severity, as ISO 11898-1 defines the fault confinement states: a controller is
*error passive* once an error counter exceeds 127 (it may no longer signal
errors actively and its frames can be delayed or lost), *bus off* once its
transmit counter exceeds 255 (it sends nothing). *Warning* is the
controller-specific early-warning level (96 on most controllers).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any, Optional

__all__ = ["Severity", "BusTrouble", "decode_error_frame", "decode_message", "from_bus_state",
           "CAN_ERR_MASK", "ERROR_PASSIVE_COUNT"]

# --- linux/can/error.h: error class, a bit set in can_id ---------------------------------
CAN_ERR_TX_TIMEOUT = 0x001   # TX timeout (by netdevice driver)
CAN_ERR_LOSTARB = 0x002      # lost arbitration / data[0]
CAN_ERR_CRTL = 0x004         # controller problems / data[1]
CAN_ERR_PROT = 0x008         # protocol violations / data[2..3]
CAN_ERR_TRX = 0x010          # transceiver status / data[4]
CAN_ERR_ACK = 0x020          # received no ACK on transmission
CAN_ERR_BUSOFF = 0x040       # bus off
CAN_ERR_BUSERROR = 0x080     # bus error (may flood!)
CAN_ERR_RESTARTED = 0x100    # controller restarted
CAN_ERR_CNT = 0x200          # TX error counter in data[6], RX error counter in data[7] (Linux 6.0+)
#: The identifier bits that can carry a class (CAN_ERR_MASK: the flags EFF/RTR/ERR masked out).
CAN_ERR_MASK = 0x1FFFFFFF

# data[1] when CAN_ERR_CRTL is set
CAN_ERR_CRTL_RX_OVERFLOW = 0x01
CAN_ERR_CRTL_TX_OVERFLOW = 0x02
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40   # recovered to error active

#: An error counter above 127 makes a node error passive (ISO 11898-1 fault confinement).
ERROR_PASSIVE_COUNT = 128

_CLASS_NAMES = (  # in the order a description lists them: worst first
    (CAN_ERR_BUSOFF, "bus off"),
    (CAN_ERR_RESTARTED, "controller restarted"),
    (CAN_ERR_TX_TIMEOUT, "TX timeout"),
    (CAN_ERR_ACK, "no ACK on transmission (is any other node on the bus?)"),
    (CAN_ERR_BUSERROR, "bus error"),
)
_CRTL_NAMES = (
    (CAN_ERR_CRTL_TX_PASSIVE, "TX error passive"),
    (CAN_ERR_CRTL_RX_PASSIVE, "RX error passive"),
    (CAN_ERR_CRTL_TX_WARNING, "TX warning level"),
    (CAN_ERR_CRTL_RX_WARNING, "RX warning level"),
    (CAN_ERR_CRTL_RX_OVERFLOW, "RX buffer overflow"),
    (CAN_ERR_CRTL_TX_OVERFLOW, "TX buffer overflow"),
    (CAN_ERR_CRTL_ACTIVE, "back to error active"),
)
_PROT_TYPES = (  # data[2]
    (0x01, "bit"), (0x02, "form"), (0x04, "stuff"), (0x08, "cannot send dominant bit"),
    (0x10, "cannot send recessive bit"), (0x20, "bus overload"), (0x40, "active error announcement"),
    (0x80, "on transmission"),
)
_PROT_LOCATIONS = {  # data[3]
    0x03: "start of frame", 0x02: "ID bits 28-21", 0x06: "ID bits 20-18", 0x04: "substitute RTR",
    0x05: "identifier extension", 0x07: "ID bits 17-13", 0x0F: "ID bits 12-5", 0x0E: "ID bits 4-0",
    0x0C: "RTR", 0x0D: "reserved bit 1", 0x09: "reserved bit 0", 0x0B: "DLC", 0x0A: "data",
    0x08: "CRC sequence", 0x18: "CRC delimiter", 0x19: "ACK slot", 0x1B: "ACK delimiter",
    0x1A: "end of frame", 0x12: "intermission",
}
_TRX_STATES = {  # data[4]
    0x04: "CANH no wire", 0x05: "CANH short to battery", 0x06: "CANH short to VCC", 0x07: "CANH short to ground",
    0x40: "CANL no wire", 0x50: "CANL short to battery", 0x60: "CANL short to VCC", 0x70: "CANL short to ground",
    0x80: "CANL short to CANH",
}


class Severity(str, enum.Enum):
    """How bad a report is for a replay, from harmless to fatal."""

    OTHER = "other"                  # a protocol error, lost arbitration, recovery...: counted
    WARNING = "warning"              # an error counter reached the warning level: counted
    ERROR_PASSIVE = "error_passive"  # frames may be delayed or lost: stop
    BUS_OFF = "bus_off"              # the controller sends nothing: stop

    @property
    def stops_run(self) -> bool:
        """True for error passive and bus off: setpoints can no longer be relied on to arrive."""
        return self in (Severity.ERROR_PASSIVE, Severity.BUS_OFF)


@dataclass(frozen=True)
class BusTrouble:
    """One decoded report: its severity, a human-readable description, the error counters if given."""

    severity: Severity
    description: str
    tx_errors: Optional[int] = None
    rx_errors: Optional[int] = None


def decode_error_frame(can_id: int, data: bytes) -> BusTrouble:
    """Decode a SocketCAN error frame from its identifier (class bits) and data (up to 8 bytes)."""
    cls = int(can_id) & CAN_ERR_MASK
    b = bytes(data)[:8].ljust(8, b"\0")  # a short frame: the missing bytes say "unspecified"
    parts = [name for bit, name in _CLASS_NAMES if cls & bit]
    if cls & CAN_ERR_CRTL:
        parts.append("controller: " + (", ".join(n for bit, n in _CRTL_NAMES if b[1] & bit) or "unspecified problem"))
    if cls & CAN_ERR_PROT:
        parts.append(_protocol(b[2], b[3]))
    if cls & CAN_ERR_LOSTARB:
        parts.append(f"lost arbitration at bit {b[0]}" if b[0] else "lost arbitration")
    if cls & CAN_ERR_TRX:
        parts.append("transceiver: " + _TRX_STATES.get(b[4], f"status 0x{b[4]:02X}" if b[4] else "unspecified"))
    tx, rx = (b[6], b[7]) if cls & CAN_ERR_CNT else (None, None)
    if tx is not None:
        parts.append(f"error counters TX {tx}, RX {rx}")
    unknown = cls & ~0x3FF
    if unknown:
        parts.append(f"unknown class bits 0x{unknown:X}")
    severity = _severity(cls, b[1], tx, rx)
    return BusTrouble(severity, "; ".join(parts) or "error frame without a class", tx, rx)


def _protocol(kind: int, location: int) -> str:
    types = ", ".join(n for bit, n in _PROT_TYPES if kind & bit) or "unspecified"
    where = _PROT_LOCATIONS.get(location)
    return f"protocol violation ({types})" + (f" at {where}" if where else "")


def _severity(cls: int, crtl: int, tx: Optional[int], rx: Optional[int]) -> Severity:
    if cls & CAN_ERR_BUSOFF:
        return Severity.BUS_OFF
    passive = cls & CAN_ERR_CRTL and crtl & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE)
    # The counters, where given, tell the state even on a frame that is not a state change.
    if passive or max(tx or 0, rx or 0) >= ERROR_PASSIVE_COUNT:
        return Severity.ERROR_PASSIVE
    if cls & CAN_ERR_CRTL and crtl & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING):
        return Severity.WARNING
    return Severity.OTHER


def decode_message(msg: Any, socketcan_layout: bool = True) -> BusTrouble:
    """Decode a python-can error frame (``is_error_frame``); ValueError for any other frame.

    With ``socketcan_layout=False`` (interfaces that do not use linux/can/error.h)
    the frame is reported as an error seen on the bus, severity OTHER.
    """
    if not getattr(msg, "is_error_frame", False):
        raise ValueError(f"not an error frame: {msg!r}")
    if socketcan_layout:
        return decode_error_frame(msg.arbitration_id, bytes(msg.data))
    return BusTrouble(Severity.OTHER, f"error frame on the bus (id 0x{msg.arbitration_id:X}, data {bytes(msg.data).hex() or '-'};"
                                      " this interface does not report its class)")


def from_bus_state(state: Any) -> Optional[BusTrouble]:
    """A python-can ``BusState`` as a report; None while the bus is fine (ACTIVE, or no state at all).

    python-can's PASSIVE means error passive on some interfaces and a listen-only
    channel on others (pcan, ixxat, systec); either way setpoints cannot be
    relied on to arrive. ERROR is bus off (ixxat: bus off or a bus coupling error).
    """
    name = getattr(state, "name", None)
    if name == "PASSIVE":
        return BusTrouble(Severity.ERROR_PASSIVE, "bus state PASSIVE (error passive or a listen-only channel)")
    if name == "ERROR":
        return BusTrouble(Severity.BUS_OFF, "bus state ERROR (bus off)")
    return None
