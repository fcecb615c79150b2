"""Simulated CiA 402 drives (CSP, first-order position response) on a CANopen network.

Each :class:`SimulatedCiA402Drive` is a :class:`canopen.LocalNode` loaded from
``handpipe/data/cia402_drive.eds``.  It follows the CiA 402 state machine from
controlwords received by RPDO or SDO, tracks the target position (0x607A) in
OPERATION_ENABLED + CSP with a first-order lag advanced on every SYNC, transmits its
TPDO (statusword + position) on SYNC, produces heartbeats and supports fault injection.

canopen 2.4 quirks handled here:

* ``LocalNode`` does not write received RPDO data into its object dictionary; an RPDO
  callback does it (through ``set_data`` so SDO and RPDO writes share one code path).
* ``LocalNode`` does not react to SYNC; the drive subscribes to COB-ID 0x80 itself.
* ``NmtSlave`` only starts the heartbeat on the INITIALISING -> PRE-OPERATIONAL
  transition and does not reboot on an NMT reset command; the drive does both.
"""

from __future__ import annotations

import gc
import json
import math
import struct
import subprocess
import sys
import threading
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Optional

import can
import canopen

from handpipe.hil.protocols import cia402 as p
from handpipe.hil.protocols.cia402 import State

__all__ = ["EDS_PATH", "SimulatedCiA402Drive", "SimDriveHost", "run_drives", "DriveProcess",
           "EMCY_FOLLOWING_ERROR"]

EDS_PATH = Path(str(resources.files("handpipe") / "data" / "cia402_drive.eds"))
SYNC_COB_ID = 0x80
EMCY_FOLLOWING_ERROR = 0x8611
_NMT_RESET_NODE, _NMT_RESET_COMM = 0x81, 0x82


def _maps(pdo: canopen.pdo.PdoBase) -> canopen.pdo.PdoMaps:
    """The maps of a node's RPDO or TPDO (canopen types ``map`` Optional on the base; RPDO and TPDO set it)."""
    if pdo.map is None:
        raise RuntimeError(f"{type(pdo).__name__} has no PDO maps")
    return pdo.map


class SimulatedCiA402Drive:
    """One simulated CiA 402 drive hosted on a connected :class:`canopen.Network`."""

    def __init__(self, network: canopen.Network, node_id: int, *,
                 time_constant_s: float = 0.02,
                 max_speed_counts_s: int = 1_000_000,
                 following_error_window: int = 1000,
                 heartbeat_ms: int = 100,
                 position_window: int = 10,
                 initial_position: int = 0,
                 eds: str | Path = EDS_PATH):
        if not time_constant_s > 0:
            raise ValueError(f"time_constant_s {time_constant_s!r} must be > 0")
        self.network = network
        self.node_id = node_id
        self.time_constant_s = float(time_constant_s)
        self.position_window = int(position_window)
        self._lock = threading.RLock()
        self.node = canopen.LocalNode(node_id, str(eds))
        self._put(p.OD_PRODUCER_HEARTBEAT_TIME, 0, int(heartbeat_ms))
        self._put(p.OD_PROFILE_VELOCITY, 0, int(max_speed_counts_s))
        self._put(p.OD_FOLLOWING_ERROR_WINDOW, 0, int(following_error_window))
        self.state = State.NOT_READY_TO_SWITCH_ON
        self._position = float(initial_position)   # actual (what the encoder reports)
        self._demand = float(initial_position)     # first-order model output
        self._velocity = 0.0
        self._frozen = False
        self._sto = False
        self._following_error = False
        self._last_cw = 0
        self._last_sync_ts: float | None = None
        self._sync_count = 0
        self._pending_rpdo: dict[tuple[int, int], bytes] = {}  # (index, subindex) -> data
        self._pdo_dirty = False
        self._closed = False
        self.node.add_write_callback(self._on_write)
        network.add_node(self.node)
        self.node.tpdo.read(from_od=True)
        self.node.rpdo.read(from_od=True)
        for rpdo in _maps(self.node.rpdo).values():
            rpdo.add_callback(self._on_rpdo)
        network.subscribe(SYNC_COB_ID, self._on_sync)
        network.subscribe(0, self._on_nmt)
        self._boot()

    # --- object dictionary helpers ----------------------------------------------------
    def _od(self, index: int, subindex: int = 0) -> canopen.objectdictionary.ODVariable:
        obj = self.node.object_dictionary[index]
        if isinstance(obj, canopen.objectdictionary.ODVariable):
            if subindex == 0:
                return obj
            raise TypeError(f"object 0x{index:04X} is a variable: it has no subindex {subindex}")
        return obj[subindex]

    def _put(self, index, subindex, value):
        """Store a value without triggering write callbacks (drive-internal update)."""
        self.node.data_store.setdefault(index, {})[subindex] = self._od(index, subindex).encode_raw(value)

    def _get(self, index, subindex=0):
        return self._od(index, subindex).decode_raw(self.node.get_data(index, subindex))

    # --- NMT / boot ------------------------------------------------------------------
    def _boot(self):
        nmt = self.node.nmt
        nmt.stop_heartbeat()
        nmt.send_command(_NMT_RESET_NODE)   # -> INITIALISING, sends boot-up frame
        nmt.send_command(0x80)              # -> PRE-OPERATIONAL, starts heartbeat (0x1017)
        with self._lock:
            self.state = State.SWITCH_ON_DISABLED   # transition 1 after "self test"
            self._refresh_statusword()

    def _on_nmt(self, can_id, data, timestamp):
        if len(data) < 2 or data[1] not in (0, self.node_id) or self._closed:
            return
        if data[0] in (_NMT_RESET_NODE, _NMT_RESET_COMM):
            if data[0] == _NMT_RESET_NODE:
                with self._lock:
                    self.state = State.NOT_READY_TO_SWITCH_ON
                    self._following_error = False
                    self._put(p.OD_ERROR_REGISTER, 0, 0)
            self._boot()

    @property
    def nmt_state(self) -> str:
        return self.node.nmt.state

    def _pdo_active(self) -> bool:
        return self.node.nmt.state == "OPERATIONAL"

    # --- reception -------------------------------------------------------------------
    def _on_rpdo(self, pdo_map):
        if not self._pdo_active() or self._closed:
            return
        values = [(var.index, var.subindex, bytes(var.get_data())) for var in pdo_map]
        trans_type = pdo_map.trans_type if pdo_map.trans_type is not None else 255
        with self._lock:
            if trans_type <= 240:          # synchronous RPDO: apply at the next SYNC
                for index, sub, data in values:
                    self._pending_rpdo[(index, sub)] = data
                return
            for index, sub, data in values:
                self.node.set_data(index, sub, data)

    def _on_write(self, index, subindex, od, data):
        """Write callback for SDO downloads and RPDO data (called before storing)."""
        if index == p.OD_CONTROLWORD:
            cw, = struct.unpack("<H", bytes(data))
            with self._lock:
                self._apply_controlword(cw)
        elif index == p.OD_MODES_OF_OPERATION:
            self._put(p.OD_MODES_OF_OPERATION_DISPLAY, 0, struct.unpack("<b", bytes(data))[0])
        elif 0x1400 <= index <= 0x1BFF:
            self._pdo_dirty = True

    def _apply_controlword(self, cw: int):
        rising_reset = bool(cw & p.CW_FAULT_RESET_BIT) and not self._last_cw & p.CW_FAULT_RESET_BIT
        self._last_cw = cw
        command = p.command_from_controlword(cw)
        if command is p.Command.FAULT_RESET and not rising_reset:
            command = None
        old = self.state
        new = p.transition(old, command)
        if new is old:
            return
        if self._sto and new in (State.SWITCHED_ON, State.OPERATION_ENABLED):
            return  # no power stage to switch on while safe torque off is active
        if old is State.FAULT:
            self._following_error = False
            self._put(p.OD_ERROR_REGISTER, 0, 0)
            self.node.emcy.reset()
        if new is State.OPERATION_ENABLED:
            self._demand = self._position    # bumpless enable
        self.state = new
        self._refresh_statusword()

    def _on_sync(self, can_id, data, timestamp):
        if self._closed:
            return
        with self._lock:
            if self._pdo_dirty:
                self._pdo_dirty = False
                self.node.tpdo.read(from_od=False)
                self.node.rpdo.read(from_od=False)
            if not self._pdo_active():
                self._last_sync_ts = timestamp
                return
            for (index, sub), value in list(self._pending_rpdo.items()):
                self.node.set_data(index, sub, value)
            self._pending_rpdo.clear()
            period_us = self._get(p.OD_COMM_CYCLE_PERIOD)
            if period_us:
                dt = period_us * 1e-6
            elif self._last_sync_ts is not None:
                dt = min(max(timestamp - self._last_sync_ts, 0.0), 0.1)
            else:
                dt = 0.0
            self._last_sync_ts = timestamp
            self._sync_count += 1
            self.step(dt)
            for tpdo in _maps(self.node.tpdo).values():
                tt = tpdo.trans_type
                if not tpdo.enabled or tt is None or not 1 <= tt <= 240:
                    continue
                if self._sync_count % tt:
                    continue
                for var in tpdo:
                    var.set_data(self.node.get_data(var.index, var.subindex))
                tpdo.transmit()

    # --- motion model ----------------------------------------------------------------
    def step(self, dt: float) -> None:
        """Advance the drive model by *dt* seconds (called on every SYNC)."""
        with self._lock:
            if dt > 0 and self.state is State.OPERATION_ENABLED \
                    and self._get(p.OD_MODES_OF_OPERATION) == p.MODE_CSP:
                lo = self._get(p.OD_SOFTWARE_POSITION_LIMIT, 1)
                hi = self._get(p.OD_SOFTWARE_POSITION_LIMIT, 2)
                target = float(self._get(p.OD_TARGET_POSITION))
                if lo < hi:
                    target = min(max(target, lo), hi)
                delta = (target - self._demand) * (1.0 - math.exp(-dt / self.time_constant_s))
                vmax = self._get(p.OD_PROFILE_VELOCITY)
                if vmax:
                    delta = max(-vmax * dt, min(vmax * dt, delta))
                self._demand += delta
                if not self._frozen:
                    self._velocity = (self._demand - self._position) / dt
                    self._position = self._demand
                else:
                    self._velocity = 0.0
                window = self._get(p.OD_FOLLOWING_ERROR_WINDOW)
                if window != 0xFFFFFFFF and abs(self._demand - self._position) > window:
                    self._following_error = True
                    self._enter_fault(EMCY_FOLLOWING_ERROR)
            elif self.state is not State.OPERATION_ENABLED:
                self._velocity = 0.0
                self._demand = self._position
            self._refresh_statusword()

    def _refresh_statusword(self):
        pos = int(round(self._position))
        pos = min(max(pos, p.INT32_MIN), p.INT32_MAX)
        target = self._get(p.OD_TARGET_POSITION)
        reached = self.state is State.OPERATION_ENABLED and abs(target - pos) <= self.position_window
        self._put(p.OD_STATUSWORD, 0, p.statusword(self.state, reached, self._following_error))
        self._put(p.OD_POSITION_ACTUAL_VALUE, 0, pos)
        vel = int(round(self._velocity))
        self._put(p.OD_VELOCITY_ACTUAL_VALUE, 0, min(max(vel, p.INT32_MIN), p.INT32_MAX))

    def _enter_fault(self, code: int):
        self.state = State.FAULT_REACTION_ACTIVE
        self._velocity = 0.0
        self._put(p.OD_ERROR_REGISTER, 0, 0x01 | (0x20 if code & 0xF000 == 0x8000 else 0))
        self.node.emcy.send(code, self._get(p.OD_ERROR_REGISTER))
        self.state = State.FAULT     # fault reaction is instantaneous in simulation
        self._refresh_statusword()

    # --- inspection ------------------------------------------------------------------
    @property
    def position(self) -> int:
        return self._get(p.OD_POSITION_ACTUAL_VALUE)

    @property
    def statusword(self) -> int:
        return self._get(p.OD_STATUSWORD)

    # --- fault injection -------------------------------------------------------------
    def stop_heartbeat(self) -> None:
        self.node.nmt.stop_heartbeat()

    def start_heartbeat(self, period_ms: int | None = None) -> None:
        if period_ms is not None:
            self._put(p.OD_PRODUCER_HEARTBEAT_TIME, 0, int(period_ms))
        self.node.nmt.start_heartbeat(self._get(p.OD_PRODUCER_HEARTBEAT_TIME))

    def raise_emcy(self, code: int = 0x1000) -> None:
        """Send an EMCY frame with *code* and go to FAULT."""
        if not 0x0100 <= code <= 0xFFFF:
            raise ValueError(f"EMCY code 0x{code:X} outside [0x0100, 0xFFFF]")
        with self._lock:
            self._enter_fault(code)

    def safe_torque_off(self, active: bool = True) -> None:
        """The safe torque off (STO) input: while active the drive refuses SWITCH ON and ENABLE
        OPERATION and stays where it is (READY TO SWITCH ON at best), as a drive whose STO
        circuit is open does."""
        with self._lock:
            self._sto = bool(active)

    def freeze(self) -> None:
        """Actual position stops moving (stalled motor); the demand keeps evolving."""
        with self._lock:
            self._frozen = True

    def resume(self) -> None:
        with self._lock:
            self._frozen = False
            self._position = self._demand if self.state is State.OPERATION_ENABLED else self._position

    # --- teardown --------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.node.nmt.stop_heartbeat()
        self.node.tpdo.stop()
        for cob_id, cb in ((SYNC_COB_ID, self._on_sync), (0, self._on_nmt)):
            try:
                self.network.unsubscribe(cob_id, cb)
            except (KeyError, ValueError):
                pass
        for rpdo in _maps(self.node.rpdo).values():
            if rpdo.enabled and rpdo.cob_id in self.network.subscribers:
                try:
                    self.network.unsubscribe(rpdo.cob_id, rpdo.on_message)
                except (KeyError, ValueError):
                    pass
        if self.node_id in self.network:
            del self.network[self.node_id]


class SimDriveHost:
    """Several simulated drives sharing one python-can bus (one canopen Network)."""

    def __init__(self, bus: can.BusABC, node_ids: Iterable[int], *, own_bus: bool = False,
                 **drive_kwargs):
        self.bus = bus
        self.own_bus = own_bus
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.05   # default 1 s makes close() block ~1 s
        self.network.connect()
        self.drives: dict[int, SimulatedCiA402Drive] = {}
        try:
            for nid in node_ids:
                self.drives[nid] = SimulatedCiA402Drive(self.network, nid, **drive_kwargs)
        except Exception:
            self.close()
            raise

    def __getitem__(self, node_id: int) -> SimulatedCiA402Drive:
        return self.drives[node_id]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        for drive in self.drives.values():
            drive.close()
        if self.network.notifier is not None:
            self.network.notifier.stop(self.network.NOTIFIER_SHUTDOWN_TIMEOUT)
            self.network.notifier = None
        if self.own_bus and self.bus is not None:
            self.bus.shutdown()
        self.network.bus = None


def run_drives(bus: can.BusABC, node_ids: Iterable[int], **drive_kwargs) -> SimDriveHost:
    """Host simulated drives with *node_ids* on *bus*; returns a host to ``close()``.

    The bus is not shut down by ``close()`` (it belongs to the caller).
    """
    return SimDriveHost(bus, node_ids, **drive_kwargs)


#: What :meth:`DriveProcess.call` may ask of a drive in the child process (its fault injection and state).
_CALLS = frozenset({"raise_emcy", "freeze", "resume", "stop_heartbeat", "start_heartbeat", "safe_torque_off",
                    "state", "position", "nmt_state"})


class DriveProcess:
    """Simulated drives in a process of their own (``python -m handpipe.hil.simdrive``), on a python-can bus
    they open there: the master's process then runs no drive model.

    A bus that reaches across processes is needed: python-can's ``udp_multicast`` (in a private network
    namespace for tests and benchmarks) or SocketCAN. The child reads one JSON request a line from its
    stdin (:meth:`call`) and answers on its stdout; it closes its drives and its bus when stdin closes.

    Args:
        interface, channel: the python-can bus (udp_multicast: wrapped in NoEcho, as a master's is).
        node_ids: the drives' node ids.
        ready_timeout_s: how long [s] the child may take to import, open its bus and boot its drives.
        realtime_priority: the child's threads under SCHED_FIFO at this priority (handpipe.hil.replay.realtime;
            the ready answer says what it got); None: the ordinary scheduler.
        drive_kwargs: :class:`SimulatedCiA402Drive`'s keyword arguments (JSON values).
    """

    def __init__(self, interface: str, channel: str, node_ids: Iterable[int], *, ready_timeout_s: float = 30.0,
                 realtime_priority: Optional[int] = None, **drive_kwargs: Any):
        self.node_ids = [int(n) for n in node_ids]
        spec = {"interface": interface, "channel": channel, "node_ids": self.node_ids, "drive_kwargs": drive_kwargs,
                "realtime_priority": realtime_priority}
        self.proc = subprocess.Popen([sys.executable, "-m", "handpipe.hil.simdrive", json.dumps(spec)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
        self.pid = self.proc.pid
        self._lock = threading.Lock()
        answer = self._answer(ready_timeout_s)
        if answer.get("ready") != sorted(self.node_ids):
            self.close()
            raise RuntimeError(f"the drive process did not start its drives: {answer}")
        self.realtime: dict = answer.get("realtime", {})

    def _answer(self, timeout_s: float) -> dict:
        """The child's next answer line; RuntimeError if it exits or says nothing within ``timeout_s`` [s]."""
        out = self.proc.stdout
        assert out is not None  # opened with stdout=PIPE
        box: list[str] = []
        reader = threading.Thread(target=lambda: box.append(out.readline()), daemon=True)
        reader.start()
        reader.join(timeout_s)
        if not box or not box[0]:
            raise RuntimeError(f"the drive process (pid {self.pid}) gave no answer within {timeout_s:g} s "
                               f"(exit code {self.proc.poll()})")
        return json.loads(box[0])

    def call(self, node_id: int, name: str, *args: Any, timeout_s: float = 10.0) -> Any:
        """Call drive ``node_id``'s method ``name`` (one of _CALLS; a property is read) in the child; its result.

        Returns once the child did it: a fault injected here is on the bus when this returns.
        """
        if name not in _CALLS:
            raise ValueError(f"{name!r} is not one of {sorted(_CALLS)}")
        with self._lock:
            stdin = self.proc.stdin
            assert stdin is not None  # opened with stdin=PIPE
            stdin.write(json.dumps({"node": int(node_id), "call": name, "args": list(args)}) + "\n")
            stdin.flush()
            answer = self._answer(timeout_s)
        if "error" in answer:
            raise RuntimeError(f"drive {node_id}: {name}{tuple(args)} failed in the drive process: {answer['error']}")
        return answer.get("result")

    def __enter__(self) -> "DriveProcess":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self, timeout_s: float = 10.0) -> None:
        """Close stdin (the child closes its drives and bus, then exits) and wait; killed after ``timeout_s`` [s]."""
        if self.proc.poll() is None:
            try:
                if self.proc.stdin is not None:
                    self.proc.stdin.close()
                self.proc.wait(timeout_s)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def _serve(spec: dict, requests: Any, answers: Any) -> None:
    """The child of :class:`DriveProcess`: host the drives on their bus, answer requests until ``requests`` ends."""
    import logging

    from handpipe.hil.bus import NoEcho

    from handpipe.hil.timing import realtime

    logging.getLogger("canopen").setLevel(logging.ERROR)  # canopen's per-frame debug and info lines
    with realtime(spec.get("realtime_priority")) as got:  # before any thread starts: they all inherit it
        raw = can.Bus(interface=spec["interface"], channel=spec["channel"])
        bus: can.BusABC = NoEcho(raw).bus if spec["interface"] == "udp_multicast" else raw
        host = run_drives(bus, spec["node_ids"], **spec["drive_kwargs"])
    # The drives' object dictionaries (thousands of objects) out of the collector's reach: a pass over them
    # holds the GIL for milliseconds, and every SYNC's answer waits (this process lives for them alone).
    gc.collect()
    gc.freeze()

    def say(answer: dict) -> None:
        answers.write(json.dumps(answer) + "\n")
        answers.flush()

    try:
        say({"ready": sorted(host.drives), "realtime": got})
        for line in requests:
            req = json.loads(line)
            try:
                if req["call"] not in _CALLS:
                    raise ValueError(f"{req['call']!r} is not one of {sorted(_CALLS)}")
                attr = getattr(host[int(req["node"])], req["call"])
                result: Optional[Any] = attr(*req["args"]) if callable(attr) else attr
                say({"result": result.value if isinstance(result, State) else result})
            except Exception as e:  # noqa: BLE001 - the parent gets it as its answer
                say({"error": f"{type(e).__name__}: {e}"})
    finally:
        host.close()
        bus.shutdown()


if __name__ == "__main__":
    _serve(json.loads(sys.argv[1]), sys.stdin, sys.stdout)
