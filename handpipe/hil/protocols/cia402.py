"""CiA 402 (CANopen drive profile) state machine and unit mapping, pure functions.

Nothing here touches a bus: the functions map statuswords to states, commands to
controlwords, compute the next command on the way to a target state, build the
statusword a (simulated) drive reports, and convert between encoder counts and SI
units.  Bit masks and values are those of the CiA 402 statusword/controlword tables.
"""

from __future__ import annotations

import enum
import math

__all__ = [
    "State", "Command", "state_from_statusword", "controlword", "command_from_controlword",
    "transition", "next_command", "statusword", "counts_to_si", "si_to_counts",
    "INT32_MIN", "INT32_MAX", "MODE_CSP",
    "OD_CONTROLWORD", "OD_STATUSWORD", "OD_MODES_OF_OPERATION", "OD_MODES_OF_OPERATION_DISPLAY",
    "OD_TARGET_POSITION", "OD_POSITION_ACTUAL_VALUE", "OD_VELOCITY_ACTUAL_VALUE",
    "OD_FOLLOWING_ERROR_WINDOW", "OD_SOFTWARE_POSITION_LIMIT", "OD_PROFILE_VELOCITY",
    "OD_PRODUCER_HEARTBEAT_TIME", "OD_ERROR_REGISTER", "OD_COMM_CYCLE_PERIOD",
]

# --- object dictionary indices -------------------------------------------------------
OD_ERROR_REGISTER = 0x1001
OD_COMM_CYCLE_PERIOD = 0x1006          # SYNC period, microseconds
OD_PRODUCER_HEARTBEAT_TIME = 0x1017    # milliseconds
OD_CONTROLWORD = 0x6040
OD_STATUSWORD = 0x6041
OD_MODES_OF_OPERATION = 0x6060
OD_MODES_OF_OPERATION_DISPLAY = 0x6061
OD_POSITION_ACTUAL_VALUE = 0x6064
OD_FOLLOWING_ERROR_WINDOW = 0x6065
OD_VELOCITY_ACTUAL_VALUE = 0x606C
OD_TARGET_POSITION = 0x607A
OD_SOFTWARE_POSITION_LIMIT = 0x607D    # sub 1 = min, sub 2 = max
OD_PROFILE_VELOCITY = 0x6081           # used as max speed (counts/s)

MODE_CSP = 8  # cyclic synchronous position

INT32_MIN = -(2 ** 31)
INT32_MAX = 2 ** 31 - 1

# --- statusword bits -----------------------------------------------------------------
SW_READY_TO_SWITCH_ON = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5          # 1 = quick stop NOT active
SW_SWITCH_ON_DISABLED = 1 << 6
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_FOLLOWING_ERROR = 1 << 13     # CSP / PP mode-specific bit

CW_FAULT_RESET_BIT = 1 << 7


class State(enum.Enum):
    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


class Command(enum.Enum):
    SHUTDOWN = "SHUTDOWN"
    SWITCH_ON = "SWITCH ON"
    ENABLE_OPERATION = "ENABLE OPERATION"
    DISABLE_VOLTAGE = "DISABLE VOLTAGE"
    QUICK_STOP = "QUICK STOP"
    DISABLE_OPERATION = "DISABLE OPERATION"
    FAULT_RESET = "FAULT RESET"


# (mask, value) per state, CiA 402 statusword table.  The value strings of State match
# canopen.profiles.p402.State402 names, so `State(node.state)` works on a BaseNode402.
_SW_MASKS = {
    State.NOT_READY_TO_SWITCH_ON: (0x004F, 0x0000),
    State.SWITCH_ON_DISABLED: (0x004F, 0x0040),
    State.READY_TO_SWITCH_ON: (0x006F, 0x0021),
    State.SWITCHED_ON: (0x006F, 0x0023),
    State.OPERATION_ENABLED: (0x006F, 0x0027),
    State.QUICK_STOP_ACTIVE: (0x006F, 0x0007),
    State.FAULT_REACTION_ACTIVE: (0x004F, 0x000F),
    State.FAULT: (0x004F, 0x0008),
}

_CONTROLWORDS = {
    Command.SHUTDOWN: 0x0006,
    Command.SWITCH_ON: 0x0007,
    Command.ENABLE_OPERATION: 0x000F,
    Command.DISABLE_VOLTAGE: 0x0000,
    Command.QUICK_STOP: 0x0002,
    Command.DISABLE_OPERATION: 0x0007,
    Command.FAULT_RESET: 0x0080,
}


def _check_u16(value: int, what: str) -> int:
    value = int(value)
    if not 0 <= value <= 0xFFFF:
        raise ValueError(f"{what} {value!r} outside UNSIGNED16 range [0, 0xFFFF]")
    return value


def state_from_statusword(sw: int) -> State:
    """Decode the device state from a statusword (0x6041) with the standard masks."""
    sw = _check_u16(sw, "statusword")
    for state, (mask, value) in _SW_MASKS.items():
        if sw & mask == value:
            return state
    raise ValueError(f"statusword 0x{sw:04X} does not encode a CiA 402 state")


def controlword(command: Command) -> int:
    """Controlword (0x6040) value for a device-control command."""
    return _CONTROLWORDS[Command(command)]


def command_from_controlword(cw: int) -> Command | None:
    """Decode a controlword into a command (device side).

    0x0007 decodes as SWITCH_ON (which is also DISABLE_OPERATION from OPERATION_ENABLED).
    Bit 7 decodes as FAULT_RESET; the drive must act only on its rising edge.
    """
    cw = _check_u16(cw, "controlword")
    if cw & CW_FAULT_RESET_BIT:
        return Command.FAULT_RESET
    if cw & 0b0010 == 0:
        return Command.DISABLE_VOLTAGE        # xxxx xx0x
    if cw & 0b0110 == 0b0010:
        return Command.QUICK_STOP             # xxxx x01x
    if cw & 0b0111 == 0b0110:
        return Command.SHUTDOWN               # xxxx x110
    if cw & 0b1111 == 0b0111:
        return Command.SWITCH_ON              # xxxx 0111
    if cw & 0b1111 == 0b1111:
        return Command.ENABLE_OPERATION       # xxxx 1111
    return None  # unreachable with the masks above, kept for clarity


def transition(state: State, command: Command | None) -> State:
    """Device-side state after receiving *command* in *state* (CiA 402 transitions)."""
    s, c = State(state), command
    S = State
    if c is None:
        return s
    if c is Command.FAULT_RESET:
        return S.SWITCH_ON_DISABLED if s is S.FAULT else s                       # 15
    if s in (S.FAULT, S.FAULT_REACTION_ACTIVE, S.NOT_READY_TO_SWITCH_ON):
        return s
    if c is Command.DISABLE_VOLTAGE:
        if s in (S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED,
                 S.QUICK_STOP_ACTIVE):
            return S.SWITCH_ON_DISABLED                                          # 7, 9, 10, 12
        return s
    if c is Command.QUICK_STOP:
        if s in (S.READY_TO_SWITCH_ON, S.SWITCHED_ON):
            return S.SWITCH_ON_DISABLED                                          # 7, 10
        if s is S.OPERATION_ENABLED:
            return S.QUICK_STOP_ACTIVE                                           # 11
        return s
    if c is Command.SHUTDOWN:
        if s in (S.SWITCH_ON_DISABLED, S.SWITCHED_ON, S.OPERATION_ENABLED):
            return S.READY_TO_SWITCH_ON                                          # 2, 6, 8
        return s
    if c in (Command.SWITCH_ON, Command.DISABLE_OPERATION):
        if s in (S.READY_TO_SWITCH_ON, S.OPERATION_ENABLED):
            return S.SWITCHED_ON                                                 # 3, 5
        return s
    if c is Command.ENABLE_OPERATION:
        if s in (S.SWITCHED_ON, S.QUICK_STOP_ACTIVE):
            return S.OPERATION_ENABLED                                           # 4, 16
        if s is S.READY_TO_SWITCH_ON:
            return S.OPERATION_ENABLED                                           # 3 + 4
        return s
    return s


def next_command(state: State, target: State) -> Command | None:
    """Next command on the standard path from *state* to *target*.

    *target* is OPERATION_ENABLED or SWITCH_ON_DISABLED.  Returns None when the target
    is reached or when the drive must change state on its own (NOT_READY_TO_SWITCH_ON,
    FAULT_REACTION_ACTIVE).  QUICK_STOP_ACTIVE is left via DISABLE_VOLTAGE (transition
    12, mandatory) rather than the optional transition 16.
    """
    s, t = State(state), State(target)
    S = State
    if t not in (S.OPERATION_ENABLED, S.SWITCH_ON_DISABLED):
        raise ValueError(f"target state {t.name} is not OPERATION_ENABLED or SWITCH_ON_DISABLED")
    if s is t or s in (S.NOT_READY_TO_SWITCH_ON, S.FAULT_REACTION_ACTIVE):
        return None
    if s is S.FAULT:
        return Command.FAULT_RESET
    if t is S.SWITCH_ON_DISABLED:
        return Command.DISABLE_VOLTAGE
    return {
        S.SWITCH_ON_DISABLED: Command.SHUTDOWN,
        S.READY_TO_SWITCH_ON: Command.SWITCH_ON,
        S.SWITCHED_ON: Command.ENABLE_OPERATION,
        S.QUICK_STOP_ACTIVE: Command.DISABLE_VOLTAGE,
    }[s]


def statusword(state: State, target_reached: bool = False,
               following_error: bool = False) -> int:
    """Statusword a drive reports in *state* (remote bit 9 set; voltage bit 4 set except
    in NOT_READY_TO_SWITCH_ON), e.g. 0x0250 in SWITCH_ON_DISABLED, 0x0237 enabled."""
    s = State(state)
    _, sw = _SW_MASKS[s]
    if s in (State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED):
        sw |= SW_QUICK_STOP
    if s is not State.NOT_READY_TO_SWITCH_ON:
        sw |= SW_VOLTAGE_ENABLED
    sw |= SW_REMOTE
    if target_reached:
        sw |= SW_TARGET_REACHED
    if following_error:
        sw |= SW_FOLLOWING_ERROR
    assert state_from_statusword(sw) is s
    return sw


# --- unit mapping --------------------------------------------------------------------
def _check_mapping(units_per_count: float, direction: int) -> None:
    if not (math.isfinite(units_per_count) and units_per_count > 0):
        raise ValueError(f"units_per_count {units_per_count!r} must be finite and > 0")
    if direction not in (1, -1):
        raise ValueError(f"direction {direction!r} must be +1 or -1")


def _check_int32(value: int, what: str) -> int:
    if not INT32_MIN <= value <= INT32_MAX:
        raise ValueError(f"{what} {value} outside int32 range [{INT32_MIN}, {INT32_MAX}]")
    return value


def counts_to_si(counts: int | float, units_per_count: float, direction: int = 1,
                 zero_offset: int = 0) -> float:
    """SI value of an encoder reading: ``direction * (counts - zero_offset) * units_per_count``.

    *zero_offset* is the count value at SI zero.  Both counts and offset must be int32.
    """
    _check_mapping(units_per_count, direction)
    if isinstance(counts, float) and not counts.is_integer():
        raise ValueError(f"counts {counts!r} is not an integer")
    counts = _check_int32(int(counts), "counts")
    zero_offset = _check_int32(int(zero_offset), "zero_offset")
    return direction * (counts - zero_offset) * units_per_count


def si_to_counts(value: float, units_per_count: float, direction: int = 1,
                 zero_offset: int = 0) -> int:
    """Inverse of :func:`counts_to_si`, rounded half away from zero, int32-checked."""
    _check_mapping(units_per_count, direction)
    if not math.isfinite(value):
        raise ValueError(f"value {value!r} is not finite")
    zero_offset = _check_int32(int(zero_offset), "zero_offset")
    raw = direction * value / units_per_count
    rel = int(math.copysign(math.floor(abs(raw) + 0.5), raw))
    counts = rel + zero_offset
    if not INT32_MIN <= counts <= INT32_MAX:
        raise ValueError(
            f"value {value!r} maps to {counts} counts, outside int32 range "
            f"[{INT32_MIN}, {INT32_MAX}]")
    return counts
