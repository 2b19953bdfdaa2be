"""CiA 402 drive profile facts: controlword commands, statusword bits and states, modes, objects, option codes."""

from __future__ import annotations

from enum import Enum

from flexrt.protocol import cia301

# Controlword commands (0x6040)
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080

# Modes of operation (0x6060 / 0x6061)
MODE_NONE = 0  # no mode assigned
MODE_CST = 10
# 0x6502 supported drive modes: the bit of each mode (pp, vl, pv, tq, hm, ip, csp, csv, cst; bit 4 is reserved)
MODE_SUPPORT_BITS = {mode: 1 << (mode - 1) for mode in (1, 2, 3, 4, 6, 7, 8, 9, MODE_CST)}

CW_FAULT_RESET_BIT = 1 << 7  # fault reset acts on the rising edge of this bit

# Object indices used by bring-up and the emulator
OD_ABORT_CONNECTION = 0x6007
OD_ERROR_CODE = 0x603F
OD_CONTROLWORD = 0x6040
OD_STATUSWORD = 0x6041
OD_QUICK_STOP_OPTION = 0x605A
OD_MODES = 0x6060
OD_MODES_DISPLAY = 0x6061
OD_POSITION_ACTUAL = 0x6064
OD_VELOCITY_ACTUAL = 0x606C
OD_TARGET_TORQUE = 0x6071
OD_MAX_TORQUE = 0x6072
OD_RATED_TORQUE = 0x6076
OD_TORQUE_ACTUAL = 0x6077
OD_QUICK_STOP_DECEL = 0x6085
OD_TORQUE_SLOPE = 0x6087
OD_POSITION_ENCODER_RES = 0x608F  # :01 encoder increments, :02 motor revolutions
OD_ADDITIONAL_POSITION = 0x60E4  # :01 link position [counts]
OD_ADDITIONAL_ENCODER_INC = 0x60E6  # :01 link (1st additional) encoder increments
OD_ADDITIONAL_ENCODER_REV = 0x60EB  # :01 per this many revolutions
OD_SUPPORTED_MODES = 0x6502

DEVICE_TYPE_402 = 0x00020192  # profile 402 (low 16 bits = 0x0192), servo drive type bits
SUPPORTED_MODES_CST_BIT = MODE_SUPPORT_BITS[MODE_CST]  # bit 9

# 0x6007 abort connection option codes (reaction to a communication loss)
ABORT_NO_ACTION = 0
ABORT_FAULT = 1
ABORT_DISABLE_VOLTAGE = 2
ABORT_QUICK_STOP = 3
ABORT_OPTION_MAX = 3
QUICK_STOP_OPTION_MAX = 8  # 0x605A: 0 disable drive function, 1..4 stop then switch on disabled, 5..8 stay

# Statusword bits
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_CST_TARGET_USED = 1 << 12  # CST mode: 1 = the target torque is followed


class DriveState(Enum):
    NOT_READY = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


_MASK_SHORT = 0x4F  # bits 0-3 and 6
_MASK_LONG = 0x6F  # bits 0-3, 5 and 6
# (mask, value, state) in the order CiA 402 lists them
_DECODE = (
    (_MASK_SHORT, 0x00, DriveState.NOT_READY),
    (_MASK_SHORT, 0x40, DriveState.SWITCH_ON_DISABLED),
    (_MASK_LONG, 0x21, DriveState.READY_TO_SWITCH_ON),
    (_MASK_LONG, 0x23, DriveState.SWITCHED_ON),
    (_MASK_LONG, 0x27, DriveState.OPERATION_ENABLED),
    (_MASK_LONG, 0x07, DriveState.QUICK_STOP_ACTIVE),
    (_MASK_SHORT, 0x0F, DriveState.FAULT_REACTION_ACTIVE),
    (_MASK_SHORT, 0x08, DriveState.FAULT),
)

# Statusword low bits the drive reports in each state (bit 4 voltage enabled and bit 5 quick stop as usual)
STATUS_BITS = {
    DriveState.NOT_READY: 0x00,
    DriveState.SWITCH_ON_DISABLED: 0x40,
    DriveState.READY_TO_SWITCH_ON: 0x21,
    DriveState.SWITCHED_ON: 0x23,
    DriveState.OPERATION_ENABLED: 0x27,
    DriveState.QUICK_STOP_ACTIVE: 0x07,
    DriveState.FAULT_REACTION_ACTIVE: 0x0F,
    DriveState.FAULT: 0x08,
}


def decode_state(statusword: int) -> DriveState | None:
    """The CiA 402 state a statusword reports, or None if it matches none (a malformed statusword)."""
    for mask, value, state in _DECODE:
        if statusword & mask == value:
            return state
    return None


def operation_enabled(statusword: int) -> bool:
    """The statusword reports Operation enabled (the one state in which the drive follows the target)."""
    return statusword & _MASK_LONG == STATUS_BITS[DriveState.OPERATION_ENABLED]


# --- objects bring-up reads or writes where the drive has them, and the data types of all it touches ---------
OD_MOTOR_RATED_CURRENT = 0x6075  # [mA]
OD_INTERPOLATION_PERIOD = 0x60C2  # :01 value (u8), :02 index (i8): period = value x 10^index s
INTERPOLATION_VALUE_SUB = 1
INTERPOLATION_INDEX_SUB = 2
ENCODER_INCREMENTS_SUB = 1  # 0x608F:01 encoder increments ...
ENCODER_REVOLUTIONS_SUB = 2  # ... per 0x608F:02 motor revolutions

_VAR_TYPES = {
    OD_ABORT_CONNECTION: cia301.DT_INTEGER16, OD_ERROR_CODE: cia301.DT_UNSIGNED16,
    OD_CONTROLWORD: cia301.DT_UNSIGNED16, OD_STATUSWORD: cia301.DT_UNSIGNED16,
    OD_QUICK_STOP_OPTION: cia301.DT_INTEGER16, OD_MODES: cia301.DT_INTEGER8, OD_MODES_DISPLAY: cia301.DT_INTEGER8,
    OD_POSITION_ACTUAL: cia301.DT_INTEGER32, OD_VELOCITY_ACTUAL: cia301.DT_INTEGER32,
    OD_TARGET_TORQUE: cia301.DT_INTEGER16, OD_MAX_TORQUE: cia301.DT_UNSIGNED16,
    OD_MOTOR_RATED_CURRENT: cia301.DT_UNSIGNED32, OD_RATED_TORQUE: cia301.DT_UNSIGNED32,
    OD_TORQUE_ACTUAL: cia301.DT_INTEGER16, OD_TORQUE_SLOPE: cia301.DT_UNSIGNED32,
    OD_SUPPORTED_MODES: cia301.DT_UNSIGNED32,
}
_ARRAY_TYPES = {  # sub 0 (highest sub-index) UNSIGNED8, then subs of one type
    OD_POSITION_ENCODER_RES: cia301.DT_UNSIGNED32, OD_ADDITIONAL_POSITION: cia301.DT_INTEGER32,
    OD_ADDITIONAL_ENCODER_INC: cia301.DT_UNSIGNED32, OD_ADDITIONAL_ENCODER_REV: cia301.DT_UNSIGNED32,
}
_RECORD_TYPES = {OD_INTERPOLATION_PERIOD: {0: cia301.DT_UNSIGNED8, INTERPOLATION_VALUE_SUB: cia301.DT_UNSIGNED8,
                                           INTERPOLATION_INDEX_SUB: cia301.DT_INTEGER8}}


def object_type(index: int, sub: int) -> int | None:
    """CiA 402 data type of a drive object flexrt touches, None if not one."""
    if index in _VAR_TYPES:
        return _VAR_TYPES[index] if sub == 0 else None
    if index in _ARRAY_TYPES:
        return cia301.DT_UNSIGNED8 if sub == 0 else _ARRAY_TYPES[index]
    return _RECORD_TYPES.get(index, {}).get(sub)


def is_structured(index: int) -> bool:
    """The object has sub-indices (ARRAY / RECORD); False for a VAR or an object flexrt does not know."""
    return index in _ARRAY_TYPES or index in _RECORD_TYPES


def interpolation_period(period: float, index: int | None = None) -> tuple[int, int] | None:
    """0x60C2 (value, index) with value x 10^index = ``period`` [s] exactly, value in 1..255; with ``index``
    given (a drive whose index is fixed) only that index; the coarsest index that fits otherwise; None: none fits."""
    for i in (index,) if index is not None else range(0, -10, -1):
        value = round(period / 10.0**i)
        if 1 <= value <= 255 and abs(value * 10.0**i - period) <= 1e-9 * period:
            return value, i
    return None
