"""The pipeline's hil stage: replay a run's trajectory on the drives a hardware config names.

On a ``virtual`` bus the drives are simulated in this process (as
``handpipe hil`` does), so the stage needs no hardware.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

from handpipe import atomic
from handpipe.errors import HardwareError
from handpipe.hil.replay import HIL_JSON

if TYPE_CHECKING:
    from handpipe.hil.safety import Mode
    from handpipe.hil.simdbc import SimulatedDbcDevice
    from handpipe.hil.simdrive import SimDriveHost


def replay_run(
    hardware: Path, sim_dir: Path, out_dir: Path, *, mode: Mode = "refuse", stop: Optional[threading.Event] = None,
    move_to_start: bool = False,
) -> dict[str, Any]:
    """Replay ``sim_dir/trajectory.parquet``; write bus.blf, feedback.parquet, hil.json into ``out_dir`` (whole).

    ``move_to_start``: move drives that are not at the first sample there first (else such a run is refused).

    Raises:
        ConfigError: the hardware config is for another hand than the simulation's build (or pins
            another build of it): nothing is sent, ``out_dir`` is not touched.
    """
    from handpipe.config.hardware import load_hardware
    from handpipe.hil.target import replay_inputs

    logging.getLogger("canopen").setLevel(logging.ERROR)  # CSP is set once by SDO on purpose
    hw = load_hardware(hardware)
    times, targets, target = replay_inputs(hw, Path(sim_dir))
    record = {"target": target}
    failure: Optional[HardwareError] = None
    with atomic.staged_dir(Path(out_dir), HIL_JSON) as tmp:
        try:
            res = replay_with_simulated_drives(hw, times, targets, tmp, mode=mode, stop=stop, move_to_start=move_to_start,
                                               record=record)
        except HardwareError as e:
            if not (tmp / HIL_JSON).is_file():
                raise
            failure = e  # refused, or a drive never enabled: hil.json says why; keep it for diagnosis
    if failure is not None:
        raise failure
    info = {"complete": res.reason == "completed", "reason": res.reason, "detail": res.summary.get("detail", "")}
    if "clamp" in res.summary:
        info["clamped_samples"] = res.summary["clamp"]["changed"]
    return info


def replay_with_simulated_drives(hw, times, targets, out_dir: Path, **kwargs):
    """:func:`handpipe.hil.replay.replay`, with simulated drives hosted here when the bus is virtual.

    The simulated drives speak the config's protocol: CiA 402 nodes, or a DBC device.
    """
    from handpipe.hil.replay import replay

    if hw.config.bus.interface != "virtual" or kwargs.get("dry_run"):
        return replay(hw, times, targets, out_dir, **kwargs)
    import can

    drive_bus = can.Bus(interface="virtual", channel=hw.config.bus.channel)
    host: SimulatedDbcDevice | SimDriveHost
    if all(d.protocol == "dbc" for d in hw.config.actuators):
        from handpipe.hil.replay import _dbc_protocol
        from handpipe.hil.simdbc import SimulatedDbcDevice

        host = SimulatedDbcDevice(drive_bus, _dbc_protocol(hw))
    else:
        from handpipe.hil.simdrive import run_drives

        host = run_drives(drive_bus, [d.node_id for d in hw.config.actuators], heartbeat_ms=hw.config.loop.heartbeat_ms)
    try:
        return replay(hw, times, targets, out_dir, **kwargs)
    finally:
        host.close()
        drive_bus.shutdown()
