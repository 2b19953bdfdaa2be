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
SDO_INITIATE_UPLOAD = 0x40  # client command specifier 2 (initiate upload), in bits 7-5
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
OD_ERROR_HISTORY = 0x1003  # :0 number of errors, :n error n (newest first): code u16 | manufacturer info << 16
OD_SYNC_PERIOD = 0x1006  # communication cycle period [us]
OD_TIME_STAMP = 0x1013  # high-resolution time stamp [us], UNSIGNED32 (wraps every ~71.6 min)
OD_CONSUMER_HEARTBEAT = 0x1016  # :n node id << 16 | time [ms]
OD_PRODUCER_HEARTBEAT = 0x1017  # [ms]
OD_IDENTITY = 0x1018  # :1 vendor id, :2 product code, :3 revision, :4 serial


def consumer_heartbeat(node_id: int, time_ms: int) -> int:
    """A 0x1016 entry: watch producer ``node_id`` with ``time_ms`` (0 in either field: entry not used)."""
    return (node_id << 16) | time_ms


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
DUMMY_INDICES = range(0x0001, 0x0008)  # data type entries a drive may take as dummy RPDO entries (EDS DummyUsage)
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
ABSENT_ABORTS = (ABORT_NO_OBJECT, ABORT_NO_SUBINDEX)  # an upload aborted so: the object is not there

# --- data types (CiA 301 table 44: the object dictionary's DataType codes) -----------------------
DT_INTEGER8 = 0x0002
DT_INTEGER16 = 0x0003
DT_INTEGER32 = 0x0004
DT_UNSIGNED8 = 0x0005
DT_UNSIGNED16 = 0x0006
DT_UNSIGNED32 = 0x0007
DT_FORMATS = {DT_INTEGER8: "b", DT_UNSIGNED8: "B", DT_INTEGER16: "h", DT_UNSIGNED16: "H", DT_INTEGER32: "i",
              DT_UNSIGNED32: "I"}  # struct format of each integer type
_INTEGER_TYPES = {(1, True): DT_INTEGER8, (1, False): DT_UNSIGNED8, (2, True): DT_INTEGER16,
                  (2, False): DT_UNSIGNED16, (4, True): DT_INTEGER32, (4, False): DT_UNSIGNED32}


def integer_type(size: int, signed: bool) -> int:
    """The integer data type of ``size`` bytes (1, 2 or 4), signed or not; ValueError for other sizes."""
    try:
        return _INTEGER_TYPES[(size, signed)]
    except KeyError:
        raise ValueError(f"no integer type of {size} bytes (1, 2 or 4)") from None


# Data types of the communication objects flexrt touches: VARs (sub 0 only), and ARRAYs / RECORDs whose sub 0
# (highest sub-index, UNSIGNED8) is followed by subs of one type
_VAR_TYPES = {OD_DEVICE_TYPE: DT_UNSIGNED32, OD_ERROR_REGISTER: DT_UNSIGNED8, OD_SYNC_PERIOD: DT_UNSIGNED32,
              OD_PRODUCER_HEARTBEAT: DT_UNSIGNED16}
_ARRAY_TYPES = {OD_ERROR_HISTORY: DT_UNSIGNED32, OD_CONSUMER_HEARTBEAT: DT_UNSIGNED32, OD_IDENTITY: DT_UNSIGNED32}
_PDO_COMM_TYPES = {0: DT_UNSIGNED8, 1: DT_UNSIGNED32, 2: DT_UNSIGNED8, 3: DT_UNSIGNED16, 5: DT_UNSIGNED16,
                   6: DT_UNSIGNED8}


def object_type(index: int, sub: int) -> int | None:
    """CiA 301 data type of a communication object flexrt touches (PDO parameters included), None if not one."""
    if is_pdo_parameter(index):
        if (index - RPDO_COMM) % 0x400 < 0x200:  # communication parameter
            return _PDO_COMM_TYPES.get(sub)
        return DT_UNSIGNED8 if sub == 0 else (DT_UNSIGNED32 if sub <= MAX_MAP_ENTRIES else None)
    if index in _VAR_TYPES:
        return _VAR_TYPES[index] if sub == 0 else None
    if index in _ARRAY_TYPES:
        return DT_UNSIGNED8 if sub == 0 else _ARRAY_TYPES[index]
    return None


def is_structured(index: int) -> bool:
    """The object has sub-indices (ARRAY / RECORD) rather than being one VAR; False for unknown objects."""
    return is_pdo_parameter(index) or index in _ARRAY_TYPES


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
EMCY_CLASSES = {  # CiA 301 table 21: error code classes (the code's top byte, or its top nibble)
    0x00: "error reset", 0x10: "generic", 0x20: "current", 0x30: "voltage", 0x40: "temperature",
    0x50: "device hardware", 0x60: "device software", 0x70: "additional modules", 0x80: "monitoring",
    0x90: "external error", 0xF0: "additional functions", 0xFF: "device specific",
}
EMCY_NAMES = {
    EMCY_CAN_OVERRUN: "CAN overrun", EMCY_HEARTBEAT_LOSS: "heartbeat loss",
    EMCY_BUS_OFF_RECOVERED: "recovered from bus-off", EMCY_PDO_LENGTH: "PDO length error",
    EMCY_RPDO_TIMEOUT: "RPDO timeout", EMCY_ENCODER: "encoder fault", EMCY_OVERCURRENT: "over-current",
    EMCY_CONTROL: "control",
}


def emcy_name(code: int) -> str:
    """What an emergency error code means, as far as flexrt knows: its name, else its class."""
    if code in EMCY_NAMES:
        return EMCY_NAMES[code]
    top = code >> 8
    return EMCY_CLASSES.get(top) or EMCY_CLASSES.get(top & 0xF0) or "unknown"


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
