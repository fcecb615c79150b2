"""A simulated actuator that speaks a DBC: it answers setpoint frames with feedback frames.

For tests and for trying a setup before the real hand is connected
(``handpipe hil-sim``): each actuator tracks its last enabled setpoint with a
first-order response, clipped to its limits, and reports its position at a
fixed rate. Faults can be injected: freeze (the position stops), fault (the
fault bit is set and the actuator disables), silence (no more feedback).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from handpipe.hil.protocols.dbc import DbcProtocol

if TYPE_CHECKING:
    import can


@dataclass
class _Axis:
    position: float = 0.0
    target: float = 0.0
    enabled: bool = False
    fault: bool = False
    frozen: bool = False
    counter: int = 0
    lo: float = float("-inf")
    hi: float = float("inf")


@dataclass
class SimulatedDbcDevice:
    """Actuators of a DBC on a python-can bus.

    Args:
        bus: the device's own python-can bus object.
        protocol: the DBC mapping (the same the host uses).
        time_constant_s: first-order response time [s].
        rate_hz: feedback frames per second and per actuator.
        limits: actuator -> (min, max) position [SI].
    """

    bus: "can.BusABC"
    protocol: DbcProtocol
    time_constant_s: float = 0.02
    rate_hz: float = 200.0
    limits: dict[str, tuple[float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        import can

        self.axes = {a: _Axis() for a in self.protocol.channels}
        for a, (lo, hi) in self.limits.items():
            self.axes[a].lo, self.axes[a].hi = lo, hi
        self._lock = threading.Lock()
        self._silent = False
        self._stop = threading.Event()
        self._notifier = can.Notifier(self.bus, [self._on_frame], timeout=0.01)
        self._thread = threading.Thread(target=self._loop, name="sim-dbc", daemon=True)
        self._thread.start()

    def _on_frame(self, frame: "can.Message") -> None:
        sp = self.protocol.decode_setpoint(frame)
        if sp is None:
            return
        actuator, position, enable, counter = sp
        with self._lock:
            ax = self.axes[actuator]
            ax.counter = counter
            if ax.fault:
                return
            ax.enabled = enable
            if enable:
                ax.target = min(max(position, ax.lo), ax.hi)

    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        last = time.perf_counter()
        while not self._stop.is_set():
            time.sleep(period)
            now = time.perf_counter()
            dt, last = now - last, now
            frames = []
            with self._lock:
                for name, ax in self.axes.items():
                    if ax.enabled and not ax.frozen:
                        # Exact first-order step over dt.
                        import math

                        ax.position += (ax.target - ax.position) * (1.0 - math.exp(-dt / self.time_constant_s))
                    frames.append(self.protocol.encode_feedback(name, ax.position, ax.enabled, ax.fault, ax.counter))
            if not self._silent:
                for f in frames:
                    try:
                        self.bus.send(f)
                    except Exception:  # a closing bus at shutdown
                        return

    def freeze(self, actuator: str) -> None:
        """The actuator's position stops changing (a jammed joint)."""
        with self._lock:
            self.axes[actuator].frozen = True

    def set_fault(self, actuator: str) -> None:
        """The actuator reports a fault and disables."""
        with self._lock:
            self.axes[actuator].fault, self.axes[actuator].enabled = True, False

    def silence(self) -> None:
        """Stop sending feedback (a lost device)."""
        self._silent = True

    def position(self, actuator: str) -> float:
        with self._lock:
            return self.axes[actuator].position

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self._notifier.stop()
