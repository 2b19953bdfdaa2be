"""CiA 301 facts: COB-IDs of the predefined connection set, NMT, heartbeat, PDO parameters, SDO aborts, EMCY.

Each fact is defined here once; the master (``flexrt.master``) and the emulated drive (``emulator``) import it.
COB-ID bases take the node id ``N`` added (``TPDO1_BASE + N``).
"""

from __future__ import annotations

# --- COB-ID bases of the predefined connection set (add the node id) ------------------------------
NMT_ID = 0x000
SYNC_ID = 0x080
EMCY_BASE = 0x080
TPDO1_BASE = 0x180
RPDO1_BASE = 0x200
TPDO2_BASE = 0x280
TPDO3_BASE = 0x380
SDO_TX_BASE = 0x580  # drive -> master
SDO_RX_BASE = 0x600  # master -> drive
HEARTBEAT_BASE = 0x700
TPDO_BASES = (TPDO1_BASE, TPDO2_BASE, TPDO3_BASE)

# COB-IDs no PDO may use (CiA 301 restricted identifiers, plus SYNC 0x080), as inclusive ranges
RESTRICTED_COB_IDS = ((0x000, 0x000), (0x001, 0x07F), (0x080, 0x080), (0x101, 0x180), (0x581, 0x5FF),
                      (0x601, 0x67F), (0x6E0, 0x6FF), (0x701, 0x77F), (0x780, 0x7FF))

# --- NMT commands and heartbeat states ----------------------------------------------------------
NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMM = 0x82
HB_BOOTUP = 0x00
HB_STOPPED = 0x04
HB_OPERATIONAL = 0x05
HB_PRE_OPERATIONAL = 0x7F
HB_STATE_NAMES = {HB_BOOTUP: "boot-up", HB_STOPPED: "stopped", HB_OPERATIONAL: "operational",
                  HB_PRE_OPERATIONAL: "pre-operational"}

# --- communication profile objects ----------------------------------------------------------------
OD_DEVICE_TYPE = 0x1000
OD_ERROR_REGISTER = 0x1001
OD_SYNC_PERIOD = 0x1006  # communication cycle period [us]
OD_CONSUMER_HEARTBEAT = 0x1016  # :n node id << 16 | time [ms]
OD_PRODUCER_HEARTBEAT = 0x1017  # [ms]
OD_IDENTITY = 0x1018  # :1 vendor id, :2 product code, :3 revision, :4 serial

COMMUNICATION_AREA = (0x1000, 0x1FFF)  # object indices reset by NMT reset communication
ALL_AREAS = (0x0000, 0xFFFF)  # ... and by NMT reset node

# --- PDO parameters ---------------------------------------------------------------------------------
RPDO_COMM = 0x1400  # + n - 1 for RPDOn: sub 1 COB-ID, sub 2 transmission type
RPDO_MAP = 0x1600  # + n - 1: sub 0 number of entries, subs 1..8 mapping entries
TPDO_COMM = 0x1800
TPDO_MAP = 0x1A00
PDO_PARAMETER_RANGE = (0x1400, 0x1BFF)
MAP_OFFSET = RPDO_MAP - RPDO_COMM  # mapping index - communication index (the same for TPDOs)
COB_INVALID = 1 << 31  # COB-ID bit 31: PDO not valid (disabled)
COB_NO_RTR = 1 << 30  # COB-ID bit 30: no RTR allowed on this PDO
COB_EXTENDED = 1 << 29  # COB-ID bit 29: 29-bit identifier
COB_ID_MASK = 0x7FF
COB_ID_RESERVED = 0x1FFFF800  # COB-ID bits 11..28: zero with an 11-bit identifier
PDO_COB_ID_SUB = 1  # communication parameter sub-indices
PDO_TRANSMISSION_SUB = 2
PDO_INHIBIT_SUB = 3  # inhibit time [100 us], changed only while the PDO is not valid
PDO_SYNC_START_SUB = 6  # SYNC start value, changed only while the PDO is not valid
MAX_PDOS = 0x200  # per direction: communication parameters 0x1400..0x15FF / 0x1800..0x19FF
MAX_MAP_ENTRIES = 8
MAX_PDO_BITS = 64
TRANSMISSION_SYNC = 1  # synchronous, every SYNC (1..240: every n-th SYNC)
TRANSMISSION_SYNC_MAX = 240
TRANSMISSION_EVENT = (254, 255)  # event-driven (manufacturer / profile specific)


def mapping(index: int, sub: int, bits: int) -> int:
    """A PDO mapping entry: object index, subindex and length [bits]."""
    return (index << 16) | (sub << 8) | bits


def unmapping(entry: int) -> tuple[int, int, int]:
    """(index, subindex, bits) of a PDO mapping entry."""
    return entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF


def is_pdo_parameter(index: int) -> bool:
    """A PDO communication or mapping parameter (0x1400..0x1BFF)."""
    return PDO_PARAMETER_RANGE[0] <= index <= PDO_PARAMETER_RANGE[1]


def is_receive_pdo_parameter(index: int) -> bool:
    """An RPDO communication or mapping parameter (0x1400..0x17FF)."""
    return RPDO_COMM <= index < TPDO_COMM


def valid_transmission_type(t: int) -> bool:
    return 0 <= t <= TRANSMISSION_SYNC_MAX or t in TRANSMISSION_EVENT


# --- SDO abort codes ----------------------------------------------------------------------------
ABORT_UNSUPPORTED = 0x06010000  # unsupported access to an object
ABORT_WRITE_ONLY = 0x06010001  # attempt to read a write only object
ABORT_READ_ONLY = 0x06010002  # attempt to write a read only object
ABORT_NO_OBJECT = 0x06020000  # object does not exist in the object dictionary
ABORT_CANNOT_MAP = 0x06040041  # object cannot be mapped to the PDO
ABORT_PDO_LENGTH = 0x06040042  # number and length of the objects exceed the PDO length
ABORT_NO_SUBINDEX = 0x06090011  # sub-index does not exist
ABORT_VALUE_RANGE = 0x06090030  # value range of parameter exceeded (write)
ABORT_VALUE_HIGH = 0x06090031  # value of parameter written too high
ABORT_VALUE_LOW = 0x06090032  # value of parameter written too low
ABORT_DEVICE_STATE = 0x08000022  # data cannot be transferred because of the present device state

# --- emergency error codes (CiA 301 communication, CiA 402 drive) ---------------------------------
EMCY_NO_ERROR = 0x0000  # error reset / no error
EMCY_OVERCURRENT = 0x2220
EMCY_ENCODER = 0x7305
EMCY_CAN_OVERRUN = 0x8110
EMCY_HEARTBEAT_LOSS = 0x8130
EMCY_BUS_OFF_RECOVERED = 0x8140
EMCY_PDO_LENGTH = 0x8210
EMCY_RPDO_TIMEOUT = 0x8250
EMCY_CONTROL = 0x8A00
EMCY_NAMES = {
    EMCY_CAN_OVERRUN: "CAN overrun", EMCY_HEARTBEAT_LOSS: "heartbeat loss",
    EMCY_BUS_OFF_RECOVERED: "recovered from bus-off", EMCY_PDO_LENGTH: "PDO length error",
    EMCY_RPDO_TIMEOUT: "RPDO timeout", EMCY_ENCODER: "encoder fault", EMCY_OVERCURRENT: "over-current",
    EMCY_CONTROL: "control",
}

# error register 0x1001 bits
ERR_GENERIC = 0x01
ERR_CURRENT = 0x02
ERR_COMMUNICATION = 0x10
ERR_PROFILE = 0x20


def error_register_bits(code: int) -> int:
    """The 0x1001 bits an emergency error code sets (by its class, the code's top nibble)."""
    if code >> 12 == 0x2:
        return ERR_GENERIC | ERR_CURRENT
    if code >> 12 == 0x8 and code != EMCY_CONTROL:
        return ERR_GENERIC | ERR_COMMUNICATION
    if code >> 12 in (0x7, 0x8):
        return ERR_GENERIC | ERR_PROFILE
    return ERR_GENERIC
