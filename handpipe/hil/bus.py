"""Opening the CAN bus a hardware config names, and watching it for trouble.

python-can's ``udp_multicast`` interface hands a process back its own frames
(multicast loopback), which a real CAN controller does not: a CANopen master
would read its own RPDOs and SYNCs as if a drive had sent them. On that
interface the bus is wrapped to drop frames with an identifier this process
has sent (CANopen gives every sender its own identifiers).
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any, Optional

from handpipe.errors import HardwareError
from handpipe.hil.protocols.can_errors import Severity, decode_message, from_bus_state

if TYPE_CHECKING:
    import can

    from handpipe.config.hardware import Bus


def open_bus(cfg: "Bus") -> "can.BusABC | NoEcho":
    """A python-can bus for the config (wrapped in :class:`NoEcho` on ``udp_multicast``); HardwareError if it cannot be opened."""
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
                super().__init__(channel=inner.channel_info)  # BusABC does not keep it

            def send(inner, msg: "can.Message", timeout: Optional[float] = None) -> None:
                outer = inner._outer
                outer.sent_ids.add(msg.arbitration_id)
                outer.inner.send(msg, timeout)

            def _recv_internal(inner, timeout: Optional[float]) -> tuple[Any, bool]:
                outer = inner._outer
                msg = outer.inner.recv(timeout)
                # An error frame's identifier is its error class, not a sender: it may equal one of ours
                # (CAN_ERR_BUSERROR is 0x80, the SYNC's) and must never be dropped.
                while msg is not None and not msg.is_error_frame and msg.arbitration_id in outer.sent_ids:
                    msg = outer.inner.recv(0.0)
                return msg, False

            def shutdown(inner) -> None:
                outer = inner._outer
                outer.inner.shutdown()
                super().shutdown()

            @property
            def state(inner) -> "can.BusState":
                return inner._outer.inner.state

            @state.setter
            def state(inner, new_state: "can.BusState") -> None:
                inner._outer.inner.state = new_state

        self.inner = bus
        self.sent_ids: set[int] = set()
        self.bus = _Bus(self)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)


#: Interfaces whose error frames follow linux/can/error.h: SocketCAN itself, and the in-process and
#: multicast buses on which handpipe's simulators (and tests) play a SocketCAN controller.
SOCKETCAN_LAYOUT = frozenset({"socketcan", "virtual", "udp_multicast"})


class BusMonitor:
    """Collects a bus's trouble reports for a replay's watchdog; thread-safe.

    Fed by error frames (it is a python-can listener: give it to a Notifier),
    by polls of ``bus.state`` and by sends that raised. Every report is
    counted by severity; the first ones are kept with their time
    (``time.perf_counter()`` [s]). Bus errors may flood, so only ``keep``
    reports are kept.
    """

    def __init__(self, socketcan_layout: bool = True, keep: int = 20):
        self.socketcan_layout = socketcan_layout
        self.keep = keep
        self._lock = threading.Lock()
        self._counts = {**{s.value: 0 for s in Severity}, "send_failures": 0}
        self._events: list[dict] = []
        self._stop: Optional[dict] = None
        self._last_state: Any = None

    def __call__(self, msg: "can.Message") -> None:
        """python-can listener: decode error frames, ignore every other frame."""
        if msg.is_error_frame:
            t = decode_message(msg, self.socketcan_layout)
            self._record("error frame", t.severity.value, t.description, t.severity.stops_run,
                         can_id=f"0x{msg.arbitration_id:03X}")

    def poll(self, bus: Any) -> None:
        """Read ``bus.state`` (interfaces that have none report ACTIVE); a change to trouble is a report."""
        try:
            state = getattr(bus, "state", None)
        except Exception:  # an interface whose state cannot be read: nothing to learn
            return
        if state is self._last_state:
            return  # a state is one report, not one per cycle
        self._last_state = state
        t = from_bus_state(state)
        if t is not None:
            self._record("bus state", t.severity.value, t.description, t.severity.stops_run)

    def send_failed(self, exc: BaseException) -> None:
        """A send raised (a bus-off controller, a full transmit queue, a closed bus): a report that stops."""
        self._record("send", "send_failures", f"send failed: {exc}", True)

    def stop_report(self) -> Optional[dict]:
        """The first report that must stop a run (error passive, bus off, a failed send), or None."""
        with self._lock:
            return self._stop

    def as_dict(self) -> dict:
        """Counts per severity and of failed sends, and the first reports; for hil.json."""
        with self._lock:
            return {**self._counts, "first": [dict(e) for e in self._events]}

    def _record(self, source: str, kind: str, description: str, stops: bool, can_id: Optional[str] = None) -> None:
        event = {"perf_counter_s": time.perf_counter(), "source": source, "kind": kind, "description": description}
        if can_id is not None:
            event["can_id"] = can_id
        with self._lock:
            self._counts[kind] += 1
            if len(self._events) < self.keep:
                self._events.append(event)
            if self._stop is None and stops:
                self._stop = event


def netns_prefix() -> tuple[list[str], str]:
    """How to run a command in a private network namespace here (for udp_multicast between processes,
    away from the host's network): ``unshare --net`` as root, else ``unshare -r --net`` (a user namespace:
    unprivileged, as on an ordinary CI runner); and, when neither works, why not. Either way the prefix
    is checked by bringing the namespace's loopback up."""
    import shutil
    import subprocess

    if not shutil.which("unshare") or not shutil.which("ip"):
        return [], "needs unshare (util-linux) and ip (iproute2)"
    tried = []
    for prefix in (["unshare", "--net"], ["unshare", "-r", "--net"]):
        res = subprocess.run([*prefix, "ip", "link", "set", "lo", "up"], capture_output=True, text=True)
        if res.returncode == 0:
            return prefix, ""
        tried.append(f"{' '.join(prefix)}: {res.stderr.strip() or res.returncode}")
    return [], "no network namespace can be made here (" + "; ".join(tried) + ")"
