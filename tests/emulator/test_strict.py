"""The emulated drive is at least as strict as a real one: each refusal with its CiA 301 SDO abort code, object by
object, for its own EDS and for each real drive's file (the object each case uses is found in the file).

The codes (sources in :mod:`emulator.pdo_rules`): 0x06020000 no object, 0x06090011 no sub-index (also any but 0 of
a VAR), 0x06010002 write of a read-only object, 0x06010001 read of a write-only object, 0x06040041 cannot be
mapped, 0x06040042 over the PDO length, 0x06010000 remapping a valid PDO or an entry while sub 0 is not 0,
0x08000022 PDO parameters outside NMT Pre-operational, 0x06090030 invalid value (COB-ID and transmission type
rules), 0x06090031 / 0x06090032 above the file's HighLimit / below its LowLimit.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Iterator

import pytest
from canopen import objectdictionary as odt
from canopen.sdo import SdoAbortedError

from flexrt.protocol import cia301
from flexrt.protocol.cia301 import mapping
from tests.emulator.test_eds_drives import ALL, config, read, write
from tests.support.drive import Bench

TPDO1, TPDO1_MAP, RPDO1, RPDO1_MAP = cia301.TPDO_COMM, cia301.TPDO_MAP, cia301.RPDO_COMM, cia301.RPDO_MAP
Action = Callable[[], object]


def _variables(od: odt.ObjectDictionary) -> list[odt.ODVariable]:
    out: list[odt.ODVariable] = []
    for index in sorted(od.indices):
        obj = od[index]
        out.extend([obj] if isinstance(obj, odt.ODVariable) else obj.subindices.values())
    return out


def _missing_index(od: odt.ObjectDictionary) -> int:
    return next(i for i in range(0x5FFF, 0x1000, -1) if i not in od)


def _disable(b: Bench, comm: int) -> None:
    write(b.node, comm, 1, read(b.node, comm, 1) | cia301.COB_INVALID)


def _cleared(b: Bench, comm: int) -> None:
    """PDO ``comm`` not valid and its mapping emptied (steps 1 and 2 of the procedure)."""
    _disable(b, comm)
    write(b.node, comm + cia301.MAP_OFFSET, 0, 0)


def _entry(b: Bench, comm: int, value: int) -> Action:
    _cleared(b, comm)
    return lambda: write(b.node, comm + cia301.MAP_OFFSET, 1, value)


def _operational(b: Bench, index: int, sub: int, value: int) -> Action:
    b.node.nmt.send_command(cia301.NMT_START)
    end = time.monotonic() + 2.0
    while not b.drive.nmt.operational and time.monotonic() < end:  # the command crosses to the serving thread
        time.sleep(0.001)
    return lambda: write(b.node, index, sub, value)


def _limit(od: odt.ObjectDictionary, high: bool) -> tuple[int, int, int] | None:
    """A writable integer object whose file limit is narrower than its type: (index, sub, value beyond it)."""
    for var in _variables(od):
        if not var.writable or var.data_type not in odt.INTEGER_TYPES:
            continue
        bits = len(var)
        signed = var.data_type in odt.SIGNED_TYPES
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
        if high and var.max is not None and var.max < hi:
            return var.index, var.subindex, var.max + 1
        if not high and var.min is not None and var.min > lo:
            return var.index, var.subindex, var.min - 1
    return None


def _beyond_limit(high: bool) -> Callable[[Bench, odt.ObjectDictionary], Action | None]:
    def case(b: Bench, od: odt.ObjectDictionary) -> Action | None:
        found = _limit(od, high)
        if found is None:
            return None
        index, sub, value = found
        var = od[index] if isinstance(od[index], odt.ODVariable) else od[index][sub]
        data = struct.pack("<q", value)[: len(var) // 8]  # raw: beyond the limit, inside the type
        return lambda: b.node.sdo.download(index, sub, data)
    return case


def _write_only(b: Bench, od: odt.ObjectDictionary) -> Action | None:
    var = next((v for v in _variables(od) if v.access_type == "wo"), None)
    return None if var is None else (lambda: b.node.sdo.upload(var.index, var.subindex))


def _too_many_entries(b: Bench, od: odt.ObjectDictionary) -> Action:
    _cleared(b, TPDO1)
    return lambda: write(b.node, TPDO1_MAP, 0, max(od[TPDO1_MAP].subindices) + 1)


def _over_64_bits(b: Bench, od: odt.ObjectDictionary) -> Action:
    _cleared(b, TPDO1)
    for sub, index in enumerate((0x6064, 0x606C, 0x6064), 1):
        write(b.node, TPDO1_MAP, sub, mapping(index, 0, 32))
    return lambda: write(b.node, TPDO1_MAP, 0, 3)


def _cob_id(b: Bench, change: Callable[[int], int], disable: bool = False) -> Action:
    if disable:
        _cleared(b, TPDO1)
    cob = read(b.node, TPDO1, 1)
    return lambda: write(b.node, TPDO1, 1, change(cob))


def _mapping_entries_limit_code(od: odt.ObjectDictionary) -> int:
    return 0x06090031 if od[TPDO1_MAP][0].max is not None else 0x06040042


CASES: dict[str, tuple[Callable[[Bench, odt.ObjectDictionary], Action | None], int | Callable]] = {
    "read of an unknown index": (lambda b, od: lambda: b.node.sdo.upload(_missing_index(od), 0), 0x06020000),
    "write of an unknown index": (lambda b, od: lambda: b.node.sdo.download(_missing_index(od), 0, bytes(4)),
                                  0x06020000),
    "read of an unknown sub-index of a record": (
        lambda b, od: lambda: b.node.sdo.upload(0x1018, max(od[0x1018].subindices) + 1), 0x06090011),
    "write of an unknown sub-index of a record": (
        lambda b, od: lambda: b.node.sdo.download(0x1018, max(od[0x1018].subindices) + 1, bytes(4)), 0x06090011),
    "read of sub-index 1 of a VAR": (lambda b, od: lambda: b.node.sdo.upload(0x1017, 1), 0x06090011),
    "write of sub-index 1 of a VAR": (lambda b, od: lambda: b.node.sdo.download(0x1017, 1, bytes(2)), 0x06090011),
    "write of a read-only object (0x1000)": (lambda b, od: lambda: b.node.sdo.download(0x1000, 0, bytes(4)),
                                             0x06010002),
    "write of a read-only object (0x6041)": (lambda b, od: lambda: b.node.sdo.download(0x6041, 0, bytes(2)),
                                             0x06010002),
    "read of a write-only object": (_write_only, 0x06010001),
    "map an object that is not PDO-mappable (0x1000)": (lambda b, od: _entry(b, TPDO1, mapping(0x1000, 0, 32)),
                                                        0x06040041),
    "map an object that does not exist": (
        lambda b, od: _entry(b, TPDO1, mapping(_missing_index(od), 0, 32)), 0x06040041),
    "map a received object into a TPDO (0x6040)": (lambda b, od: _entry(b, TPDO1, mapping(0x6040, 0, 16)),
                                                   0x06040041),
    "map a sent object into an RPDO (0x6041)": (lambda b, od: _entry(b, RPDO1, mapping(0x6041, 0, 16)),
                                                0x06040041),
    "map with the wrong length": (lambda b, od: _entry(b, TPDO1, mapping(0x6064, 0, 16)), 0x06040041),
    "map over 64 bits": (_over_64_bits, 0x06040042),
    "more entries than the mapping has": (_too_many_entries, _mapping_entries_limit_code),
    "an entry of a valid PDO": (lambda b, od: lambda: write(b.node, TPDO1_MAP, 1, mapping(0x6041, 0, 16)),
                                0x06010000),
    "sub 0 of a valid PDO": (lambda b, od: lambda: write(b.node, TPDO1_MAP, 0, 0), 0x06010000),
    "an entry while sub 0 is not 0": (
        lambda b, od: (_disable(b, TPDO1), lambda: write(b.node, TPDO1_MAP, 1, mapping(0x6041, 0, 16)))[1],
        0x06010000),
    "PDO communication parameter in Operational": (
        lambda b, od: _operational(b, TPDO1, 1, read(b.node, TPDO1, 1) | cia301.COB_INVALID), 0x08000022),
    "PDO mapping parameter in Operational": (lambda b, od: _operational(b, TPDO1_MAP, 0, 0), 0x08000022),
    "COB-ID with bit 29 (29-bit id)": (
        lambda b, od: _cob_id(b, lambda c: c | cia301.COB_INVALID | cia301.COB_EXTENDED), 0x06090030),
    "COB-ID: a new CAN-ID for a valid PDO": (lambda b, od: _cob_id(b, lambda c: c + 1), 0x06090030),
    "COB-ID: a restricted CAN-ID (0x701)": (
        lambda b, od: _cob_id(b, lambda c: (c & ~0x7FF & ~cia301.COB_INVALID) | 0x701, disable=True), 0x06090030),
    "COB-ID: valid with nothing mapped": (
        lambda b, od: _cob_id(b, lambda c: c & ~cia301.COB_INVALID, disable=True), 0x06090030),
    "transmission type 241 (reserved)": (lambda b, od: (_disable(b, TPDO1), lambda: write(b.node, TPDO1, 2, 241))[1],
                                         0x06090030),
    "a value above the file's HighLimit": (_beyond_limit(high=True), 0x06090031),
    "a value below the file's LowLimit": (_beyond_limit(high=False), 0x06090032),
}


@pytest.fixture(scope="module", params=ALL)
def bench(request: pytest.FixtureRequest) -> Iterator[Bench]:
    """One drive per file for the module; each test starts from an NMT reset node (all objects restored)."""
    with Bench(config(request.param)) as b:
        b.start()
        yield b


@pytest.fixture
def drive(bench: Bench) -> Bench:
    bench.master.nmt(cia301.NMT_RESET_NODE)
    assert bench.drive.nmt.state.value == cia301.HB_PRE_OPERATIONAL
    return bench


@pytest.mark.parametrize("case", CASES)
def test_refusal(drive: Bench, case: str) -> None:
    prepare, code = CASES[case]
    b = drive
    with b.serving():
        od = b.node.object_dictionary
        action = prepare(b, od)
        if action is None:
            pytest.skip(f"{b.drive.objs.eds_path.name} has no object for this case")
        with pytest.raises(SdoAbortedError) as e:
            action()
        want = code(od) if callable(code) else code
        assert e.value.code == want, f"0x{e.value.code:08X}, expected 0x{want:08X}"


def test_cob_id_bit_30_stays_as_the_file_has_it(drive: Bench) -> None:
    """Object by object: where a PDO's default COB-ID has bit 30 (no RTR) set, a write with bit 30 clear is
    refused (0x06090030); where it is clear, both are accepted. Bit 31 (not valid) is set in each write."""
    b = drive
    with b.serving():
        od = b.node.object_dictionary
        comms = [i for i in sorted(od.indices) if 0x1400 <= i <= 0x15FF or 0x1800 <= i <= 0x19FF]
        refused = []
        for comm in comms:
            cob = read(b.node, comm, 1)
            try:
                write(b.node, comm, 1, (cob | cia301.COB_INVALID) & ~cia301.COB_NO_RTR)
            except SdoAbortedError as e:
                assert e.code == 0x06090030
                refused.append(comm)
                write(b.node, comm, 1, cob | cia301.COB_INVALID)  # with bit 30: accepted
        assert refused == [c for c in comms if read(b.node, c, 1) & cia301.COB_NO_RTR]
    assert bool(refused) == (b.drive.objs.eds_path.name in ("maxon-epos4.eds", "nanotec-c5e.eds")), refused
