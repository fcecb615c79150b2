"""Opening the CAN bus a hardware config names.

python-can's ``udp_multicast`` interface hands a process back its own frames
(multicast loopback), which a real CAN controller does not: a CANopen master
would read its own RPDOs and SYNCs as if a drive had sent them. On that
interface the bus is wrapped to drop frames with an identifier this process
has sent (CANopen gives every sender its own identifiers).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Optional

from handpipe.errors import HardwareError

if TYPE_CHECKING:
    import can

    from handpipe.config.hardware import Bus


def open_bus(cfg: "Bus") -> "can.BusABC":
    """A python-can bus for the config; HardwareError if it cannot be opened."""
    import can

    try:
        bus = can.Bus(interface=cfg.interface, channel=cfg.channel, bitrate=cfg.bitrate, fd=cfg.fd)
    except Exception as e:  # python-can raises interface-specific errors
        raise HardwareError(f"cannot open CAN bus {cfg.interface}:{cfg.channel}: {e}") from e
    return NoEcho(bus) if cfg.interface == "udp_multicast" else bus


class NoEcho:
    """Wraps a python-can bus and drops received frames whose identifier this side has sent."""

    def __init__(self, bus: "can.BusABC"):
        import can

        class _Bus(can.BusABC):  # a real BusABC, so Notifier and canopen accept it
            def __init__(inner, outer: "NoEcho") -> None:
                inner._outer = outer
                inner.channel_info = f"no-echo {bus.channel_info}"
                super().__init__(channel=None)

            def send(inner, msg: "can.Message", timeout: Optional[float] = None) -> None:
                outer = inner._outer
                outer.sent_ids.add(msg.arbitration_id)
                outer.inner.send(msg, timeout)

            def _recv_internal(inner, timeout: Optional[float]) -> tuple[Any, bool]:
                outer = inner._outer
                msg = outer.inner.recv(timeout)
                while msg is not None and msg.arbitration_id in outer.sent_ids:
                    msg = outer.inner.recv(0.0)
                return msg, False

            def shutdown(inner) -> None:
                outer = inner._outer
                outer.inner.shutdown()
                super().shutdown()

            @property
            def state(inner):  # type: ignore[no-untyped-def]
                return inner._outer.inner.state

        self.inner = bus
        self.sent_ids: set[int] = set()
        self.bus = _Bus(self)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)
