"""Actuators described by a user's DBC file (cantools): setpoint and feedback frames.

Pure encode/decode: which message and signal carry each actuator's setpoint
and feedback comes from the hardware config; values are the signals' physical
values, which for handpipe's drives are encoder counts (SI / units_per_count,
as for CiA 402). cantools refuses a value outside the signal's
range (EncodeError), which this module turns into a HardwareError naming it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Optional

from handpipe.errors import HardwareError

if TYPE_CHECKING:
    import can
    import cantools

#: The example DBC shipped with handpipe (two drives).
SHIPPED_DBC = Path(__file__).resolve().parent.parent.parent / "data" / "hand_actuators.dbc"


@dataclass(frozen=True)
class DbcChannel:
    """Where one actuator's setpoint and feedback live in the DBC."""

    actuator: str
    setpoint_message: str
    setpoint_signal: str
    feedback_message: str
    feedback_signal: str
    enable_signal: Optional[str] = "enable"
    enabled_signal: Optional[str] = "enabled"
    fault_signal: Optional[str] = "fault"
    counter_signal: Optional[str] = "counter"


@dataclass(frozen=True)
class Feedback:
    """A decoded feedback frame."""

    actuator: str
    position: float
    enabled: bool
    fault: bool
    counter: Optional[int]


def load_dbc(path: Path) -> "cantools.database.Database":
    """Read a DBC file (cantools); a bad file is a HardwareError naming it (and where, never what it holds)."""
    import re

    import cantools

    try:
        db = cantools.database.load_file(str(path), database_format="dbc")
    except Exception as e:  # cantools raises parser-specific errors
        # cantools quotes the offending text; a file that is not a DBC may hold anything (secrets too).
        where = re.search(r"line (\d+), column (\d+)", str(e))
        at = f" (invalid syntax at line {where[1]}, column {where[2]})" if where else f" ({type(e).__name__})"
        raise HardwareError(f"{path} is not a DBC file cantools can read{at}") from None
    if not isinstance(db, cantools.database.Database):  # a "dbc" file is a CAN database (not a diagnostics one)
        raise HardwareError(f"{path} is not a CAN database")
    return db


def signal_range(db: "cantools.database.Database", message: str, signal: str) -> tuple[int, int]:
    """The whole values [the signal's unit: counts] ``signal`` of ``message`` carries: its raw bit range
    (length, signedness) scaled, within its declared minimum/maximum when the DBC gives them."""
    import math

    sig = db.get_message_by_name(message).get_signal_by_name(signal)
    raw = (-(2 ** (sig.length - 1)), 2 ** (sig.length - 1) - 1) if sig.is_signed else (0, 2**sig.length - 1)
    ends = sorted(r * sig.scale + sig.offset for r in raw)
    lo = max(ends[0], sig.minimum) if sig.minimum is not None else ends[0]
    hi = min(ends[1], sig.maximum) if sig.maximum is not None else ends[1]
    return math.ceil(lo), math.floor(hi)


def _signal(values: Mapping[str, float], name: Optional[str], default: float) -> float:
    """The value of signal ``name`` in ``values``; ``default`` when the channel has no such signal (None) or the frame lacks it."""
    return values[name] if name is not None and name in values else default


class DbcProtocol:
    """Encode setpoints and decode feedback for a set of actuators of one DBC."""

    def __init__(self, db: "cantools.database.Database", channels: list[DbcChannel]):
        self.db = db
        self.channels = {c.actuator: c for c in channels}
        self._by_feedback_id: dict[int, DbcChannel] = {}
        for c in channels:
            for kind, msg_name, sig in (("setpoint", c.setpoint_message, c.setpoint_signal), ("feedback", c.feedback_message, c.feedback_signal)):
                try:
                    msg = db.get_message_by_name(msg_name)
                except KeyError:
                    names = ", ".join(m.name for m in db.messages)
                    raise HardwareError(f"actuator {c.actuator!r}: no {kind} message {msg_name!r} in the DBC; messages: {names}") from None
                if sig not in [s.name for s in msg.signals]:
                    raise HardwareError(
                        f"actuator {c.actuator!r}: message {msg_name!r} has no signal {sig!r}; signals: "
                        + ", ".join(s.name for s in msg.signals)
                    )
            self._by_feedback_id[db.get_message_by_name(c.feedback_message).frame_id] = c

    def encode_setpoint(self, actuator: str, position: float, enable: bool = True, counter: int = 0) -> "can.Message":
        """The setpoint frame of ``actuator`` for ``position`` [the signal's unit: counts]."""
        import can
        import cantools

        c = self.channels[actuator]
        msg = self.db.get_message_by_name(c.setpoint_message)
        values: dict[str, float] = {s.name: 0 for s in msg.signals}
        values[c.setpoint_signal] = position
        if c.enable_signal in values:
            values[c.enable_signal] = int(enable)
        if c.counter_signal in values:
            values[c.counter_signal] = counter % 256
        try:
            data = msg.encode(values)
        except cantools.database.EncodeError as e:
            raise HardwareError(f"actuator {actuator!r}: setpoint {position!r} cannot be encoded: {e}") from e
        return can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=msg.is_extended_frame)

    def decode_feedback(self, frame: "can.Message") -> Optional[Feedback]:
        """The feedback carried by ``frame``, or None if it is not a feedback frame of ours."""
        c = self._by_feedback_id.get(frame.arbitration_id)
        if c is None:
            return None
        values = self._signals(frame)
        return Feedback(
            actuator=c.actuator,
            position=float(values[c.feedback_signal]),
            enabled=bool(_signal(values, c.enabled_signal, 1)),
            fault=bool(_signal(values, c.fault_signal, 0)),
            counter=int(values[c.counter_signal]) if c.counter_signal is not None and c.counter_signal in values else None,
        )

    def decode_setpoint(self, frame: "can.Message") -> Optional[tuple[str, float, bool, int]]:
        """(actuator, position, enable, counter) of a setpoint frame, or None (for devices and logs)."""
        for c in self.channels.values():
            msg = self.db.get_message_by_name(c.setpoint_message)
            if msg.frame_id == frame.arbitration_id:
                v = self._signals(frame)
                return c.actuator, float(v[c.setpoint_signal]), bool(_signal(v, c.enable_signal, 1)), int(_signal(v, c.counter_signal, 0))
        return None

    def _signals(self, frame: "can.Message") -> dict[str, float]:
        """The signal values of ``frame`` (a message of the DBC), as numbers (no choice names)."""
        decoded = self.db.decode_message(frame.arbitration_id, bytes(frame.data), decode_choices=False)
        if not isinstance(decoded, dict):  # a list only for a container message decoded with decode_containers
            raise HardwareError(f"frame 0x{frame.arbitration_id:X} is a container message; handpipe decodes no containers")
        values: dict[str, float] = {}
        for name, value in decoded.items():
            if not isinstance(value, (int, float)):  # choices are not decoded: every value is a number
                raise HardwareError(f"signal {name!r} of frame 0x{frame.arbitration_id:X} decoded to {value!r}, not a number")
            values[name] = value
        return values

    def encode_feedback(self, actuator: str, position: float, enabled: bool, fault: bool, counter: int) -> "can.Message":
        """A feedback frame (what a device sends)."""
        import can

        c = self.channels[actuator]
        msg = self.db.get_message_by_name(c.feedback_message)
        values: dict[str, float] = {s.name: 0 for s in msg.signals}
        values[c.feedback_signal] = position
        for sig, v in ((c.enabled_signal, int(enabled)), (c.fault_signal, int(fault)), (c.counter_signal, counter % 256)):
            if sig in values:
                values[sig] = v
        return can.Message(arbitration_id=msg.frame_id, data=msg.encode(values), is_extended_id=msg.is_extended_frame)
