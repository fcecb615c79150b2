"""Child processes that die with handpipe, and leftovers of processes that did not finish.

A SIGKILL gives a process no chance to clean up, so the rules live in the
children and in the next start: a child asks the kernel to kill it when its
parent dies (Linux ``PR_SET_PDEATHSIG``; elsewhere a thread that watches the
parent's pid), and a temporary carries its owner's pid in its name so that a
later start can tell a dead owner's leftovers from a live process's work.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from typing import Callable, Optional

#: How often the portable watchdog looks at the parent [s].
WATCH_PERIOD_S = 0.5

_PR_SET_PDEATHSIG = 1


def _prctl() -> Optional[Callable[..., int]]:
    """libc's prctl, or None off Linux."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


def die_with_parent(parent_pid: int) -> None:
    """Make this process exit when ``parent_pid`` (its parent) dies, SIGKILL of the parent included.

    Call it first thing in a child (a pool worker's initializer). On Linux the
    kernel sends SIGKILL at the parent's death; elsewhere a daemon thread polls
    the parent pid every :data:`WATCH_PERIOD_S` and exits the process.
    """
    prctl = _prctl()
    if prctl is not None and prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0:
        if os.getppid() != parent_pid:  # the parent died before the request was in place
            os._exit(1)
        return

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(WATCH_PERIOD_S)
        os._exit(1)

    threading.Thread(target=watch, name="handpipe-parent-watchdog", daemon=True).start()


def child_preexec() -> Optional[Callable[[], None]]:
    """A ``preexec_fn`` for :class:`subprocess.Popen` that makes the child die with this process.

    It also puts the child in its own process group, so that a Ctrl-C reaches
    handpipe, which then stops the child itself (imageio-ffmpeg does the same).
    None where PR_SET_PDEATHSIG does not exist: the caller kills the child in a
    ``finally`` (which covers everything but a SIGKILL).
    """
    prctl = _prctl()
    if prctl is None:
        return None
    parent = os.getpid()
    sigkill = int(signal.SIGKILL)

    # Runs between fork and exec: only a setpgid and a libc call, nothing that allocates much.
    def preexec() -> None:
        os.setpgid(0, 0)
        prctl(_PR_SET_PDEATHSIG, sigkill, 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)

    return preexec


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists on this machine (a zombie counts as alive)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True
