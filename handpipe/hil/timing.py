"""How a replay loop keeps time: a wait to a due time, and a real-time scheduling class for the loop.

Measured in benchmarks/README.md (HIL): time.sleep wakes 68-136 us late here at the median (timer slack
50 us, a VM's wake-up), a bus thread holding the GIL keeps a waking loop waiting up to the switch
interval, and a busy host delays a waking thread by milliseconds under the ordinary scheduler.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from typing import Iterator, Optional

#: How long before a cycle is due [s] the loop stops sleeping and watches the clock: time.sleep wakes
#: 68-136 us late here (median; timer slack 50 us, a VM's wake-up; benchmarks/README.md, HIL).
SPIN_S = 0.0002


def sleep_until(due: float, spin_s: float = SPIN_S) -> None:
    """Return at ``due`` [perf_counter s]: time.sleep until ``spin_s`` [s] before it, then a spin on the clock.

    The spin holds the GIL for at most ``spin_s``, about 5 % of a 265 Hz cycle; a thread waiting for the GIL
    gets it when the loop's next send or sleep lets it go.
    """
    remaining = due - time.perf_counter()
    if remaining > spin_s:
        time.sleep(remaining - spin_s)
    while time.perf_counter() < due:
        pass


@contextlib.contextmanager
def realtime(priority: Optional[int]) -> Iterator[dict]:
    """Run the calling thread under SCHED_FIFO at ``priority`` (1-99) inside the block; None: leave it as it is.

    Threads started inside the block inherit it (glibc's default): a replay's bus receive thread does. On a
    shared host the ordinary scheduler lets a busy process delay a waking loop by milliseconds (bench_hil at
    265 Hz beside other jobs: p99 jitter 60-134 % of the period, 0.0-0.8 % under SCHED_FIFO with the drives
    in their own process; benchmarks/README.md, HIL). Yields what was
    got: {"policy", "priority"}, or {"priority", "error"} when the system refused (no privilege, no such
    policy): the run goes on under the ordinary scheduler then. The thread's old policy is restored after.
    """
    if priority is None:
        yield {}
        return
    try:
        old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (AttributeError, OSError, ValueError) as e:  # no sched_* (not Linux), EPERM, a priority out of range
        yield {"priority": int(priority), "error": f"{type(e).__name__}: {e}"}
        return
    try:
        yield {"policy": "SCHED_FIFO", "priority": int(priority)}
    finally:
        os.sched_setscheduler(0, old_policy, old_param)


#: The interpreter's thread switch interval during a replay [s] (CPython's default is 5 ms): a loop thread
#: that wakes while a bus thread holds the GIL waits up to this long for it (benchmarks/README.md, HIL).
SWITCH_INTERVAL_S = 0.0005


@contextlib.contextmanager
def switch_interval(seconds: float) -> Iterator[None]:
    """sys.setswitchinterval(``seconds``) inside the block (process-wide), the old interval restored after."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(old)
