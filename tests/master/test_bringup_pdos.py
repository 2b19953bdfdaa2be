"""PDO configuration details: a mapping parameter an EDS declares as an ARRAY, and what canopen's PDO read costs.

canopen's ``PdoMap.save`` writes no mapping entry into an ARRAY-typed mapping parameter (it iterates the entries up to
sub 0 just after setting sub 0 to 0), so the drive keeps its old entries under the new count;
:class:`flexrt.master.bringup.dictionary.DriveDictionary` re-declares such parameters as RECORDs. Tested on the
emulator's own EDS with 0x1A00 turned into an ARRAY, which the emulated drive plays too.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from canopen import objectdictionary as odt

from emulator.nmt import NmtState
from emulator.od import EDS_PATH
from flexrt.master.bringup.dictionary import DriveDictionary
from flexrt.master.bringup.pdoconfig import learn_cob_id
from flexrt.master.bringup.sdoaccess import DriveSdo
from tests.support.bringup import Parts, parts_factory
from tests.support.config import drive_config, make_config
from tests.support.drive import Bench

SECTION = "[1A00]\nParameterName=TPDO1 mapping parameter\nObjectType=0x9"


@pytest.fixture
def make() -> Iterator[Callable[..., Parts]]:
    yield from parts_factory()


@pytest.fixture
def array_eds(tmp_path: Path) -> Path:
    """The emulator's EDS with TPDO1's mapping parameter 0x1A00 declared as an ARRAY (ObjectType 0x8)."""
    text = EDS_PATH.read_text()
    assert SECTION in text
    path = tmp_path / "array-mapping.eds"
    path.write_text(text.replace(SECTION, SECTION.replace("0x9", "0x8")))
    return path


def test_canopen_alone_writes_no_entry_into_an_array_mapping(array_eds: Path) -> None:
    """The defect the repair is for (canopen 2.4.1): the drive keeps its default entries under the new count."""
    cfg = make_config(drive={"eds": str(array_eds)})
    bench = Bench(cfg)
    try:
        bench.start()
        assert isinstance(bench.node.object_dictionary[0x1A00], odt.ODArray)
        with bench.serving():
            tpdo = bench.node.tpdo[1]
            tpdo.read()
            before = [bench.drive.objs.stored(0x1A00, s) for s in range(1, 4)]
            tpdo.clear()
            tpdo.add_variable(0x6077)  # the default mapping's 2nd entry first
            tpdo.add_variable(0x6041)
            tpdo.save()
            after = [bench.drive.objs.stored(0x1A00, s) for s in range(0, 3)]
        assert after == [2, *before[:2]], "canopen writes ARRAY mapping entries now: the repair can go"
        assert after[1] != 0x60770010
    finally:
        bench.close()


def test_an_array_mapping_parameter_is_mapped_all_the_same(make, array_eds: Path) -> None:
    assert isinstance(DriveDictionary.from_eds(str(array_eds), 1).od[0x1A00], odt.ODRecord)
    p = make(make_config(drive={"eds": str(array_eds)}))
    p.session.bring_up()
    p.wait_nmt(NmtState.OPERATIONAL)
    assert p.drive.pdos.tpdos[0].keys == ((0x6041, 0), (0x60E4, 1), (0x6077, 0))


def test_flexrt_reads_only_the_cob_ids_of_canopens_pdo_read() -> None:
    """What the PDO read costs on Nanotec's 8 + 8 PDOs: canopen's ``read()`` of all maps against the COB-IDs that
    bring-up needs (bit 30 and validity), the rest of the mapping being rewritten or left disabled anyway."""
    cfg = drive_config("nanotec-c5e.eds")
    bench = Bench(cfg)
    try:
        bench.start()
        with bench.serving():
            n0 = bench.drive.counters.sdo_requests
            bench.node.tpdo.read()
            bench.node.rpdo.read()
            full = bench.drive.counters.sdo_requests - n0
            sdo = DriveSdo(bench.node, DriveDictionary(bench.node.object_dictionary, cfg.drive.eds), 0.2)
            n1 = bench.drive.counters.sdo_requests
            raws = [learn_cob_id(sdo, maps[n], f"PDO{n}") for maps in (bench.node.tpdo.map, bench.node.rpdo.map)
                    for n in maps]
            ours = bench.drive.counters.sdo_requests - n1
        assert len(raws) == ours == 16 and full >= 4 * ours
        print(f"Nanotec PDO read: canopen read() {full} uploads, COB-IDs only {ours}")
    finally:
        bench.close()


def test_pdos_the_drive_ships_disabled_are_left_as_they_are(make) -> None:
    """EPOS4's TPDO2-4 ship as 0xC0000280 + N ... (bits 31 and 30): with the compact layout nothing is written to
    them."""
    p = make(drive_config("maxon-epos4.eds"))
    file_ids = {n: p.drive.objs.file_value(0x1800 + n, 1) for n in range(4)}
    assert file_ids[1] == 0xC0000281 and file_ids[3] == 0xC0000481
    p.session.bring_up()
    assert (0x1801, 1) not in p.downloads.data and (0x1803, 1) not in p.downloads.data
