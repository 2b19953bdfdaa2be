"""PDO configuration at bring-up with canopen's PDO maps: the layout's PDOs mapped, every other PDO disabled.

For each PDO of ``drive.pdo_layout`` (:mod:`flexrt.master.pdomap`: RPDO1 and TPDO1-3, the link encoder being the
object ``drive.link_position`` names) canopen's ``PdoMap`` does the work: ``clear``, ``add_variable`` (sizes and
types from the drive's dictionary), transmission type 1, and ``save``, which follows CiA 301's order (COB-ID with
bit 31 set, transmission type, mapping sub 0 = 0, the entries, sub 0 = n, COB-ID with bit 31 clear). Every other
PDO of the drive (RPDO2.., the TPDOs the layout leaves out, TPDO4..; their count from the EDS or probed) gets only
its COB-ID bit 31 set, if it is not disabled already.

COB-ID bits (CiA 301): bit 31 disables/enables, bit 30 (no RTR) is kept as the drive reports it (several drives set
it by default: EPOS4's TPDO1 is 0x40000180 + N), bit 29 (29-bit identifier) is never set for the 11-bit ids the
layouts use. Of canopen's ``PdoMap.read`` only the COB-ID part is done (:func:`learn_cob_id`): the full read uploads
every mapping entry of every PDO, which bring-up then rewrites or leaves disabled (Nanotec's 8 + 8 PDOs, emulated:
83 uploads against 16, ``tests/master/test_bringup_pdos.py``), and logs a warning for each default entry that a
dictionary learnt over SDO does not hold.

Before any write the objects are checked against the dictionary: present, of the layout's size (the link encoder
INTEGER32), writable for an RPDO and readable for a TPDO, and PDO-mappable as the EDS says; each refusal is one
line naming the object and what to set.
"""

from __future__ import annotations

from canopen.pdo import PdoMap
from canopen.sdo import SdoAbortedError

from flexrt.master import pdomap
from flexrt.master.bringup.dictionary import object_name
from flexrt.master.bringup.sdoaccess import DriveSdo, abort_text
from flexrt.protocol import cia301

LINK_HINT = ("set drive.link_position to the object carrying the link encoder (INTEGER32, PDO-mappable: e.g. "
             "0x60E4:1, Elmo Gold 0x20A0:0)")


def planned(node_id: int, layout: str, link: pdomap.ObjectLike) -> tuple[pdomap.Pdo, ...]:
    """RPDO1 then TPDO1-3 of ``layout`` with ``link`` as the link encoder (disabled ones: ``entries`` None)."""
    return (pdomap.rpdo(node_id), *pdomap.tpdos(node_id, layout, link))


def check_objects(sdo: DriveSdo, pdos: tuple[pdomap.Pdo, ...], link: pdomap.ObjectLike) -> None:
    """Each mapped object exists, has the entry's size, the direction's access and, per the EDS, is mappable."""
    for p in pdos:
        receive = cia301.is_receive_pdo_parameter(p.comm)
        for entry in p.entries or ():
            index, sub, bits = cia301.unmapping(entry)
            is_link = (index, sub) == (link.index, link.sub)
            what = "link position" if is_link else ""
            name = f"check {p.name} {object_name(index, sub)}"
            hint = LINK_HINT if is_link else "a CiA 402 drive in cyclic synchronous torque needs it"
            var = sdo.require(name, index, sub, hint, what, cia301.DT_INTEGER32 if is_link else None)
            label = f"{object_name(index, sub)} {what}".strip()
            if len(var) != bits:
                kind = "INTEGER32" if is_link else f"{bits} bits"
                raise sdo.fail(name, f"{label} has {len(var)} bits in the drive's dictionary, {p.name} maps it as "
                               f"{kind}" + (f": {LINK_HINT}" if is_link else ""))
            if is_link and var.data_type != cia301.DT_INTEGER32:
                raise sdo.fail(name, f"{label} is not an INTEGER32 (data type 0x{var.data_type:04X}): {LINK_HINT}")
            if not (var.writable if receive else var.readable):
                raise sdo.fail(name, f"{label} is not {'writable' if receive else 'readable'} ({var.access_type}), "
                               f"{p.name} cannot carry it")
            if sdo.dictionary.mappable(index, sub) is False:
                raise sdo.fail(name, f"{label} is not PDO-mappable on this drive (its EDS: PDOMapping=0)"
                               + (f": {LINK_HINT}" if is_link else ""))


def configure(sdo: DriveSdo, node_id: int, layout: str, link: pdomap.ObjectLike) -> tuple[int, int]:
    """Map the layout's PDOs and disable the drive's others; returns the drive's (RPDO, TPDO) counts."""
    pdos = planned(node_id, layout, link)
    check_objects(sdo, pdos, link)
    node = sdo.node
    with sdo.step("count PDOs"):
        numbers = {True: sdo.dictionary.pdo_numbers(True), False: sdo.dictionary.pdo_numbers(False)}
    if not sdo.dictionary.from_file:  # the learnt PDO parameters: canopen's maps built on them now
        node.rpdo.map = type(node.rpdo.map)(cia301.RPDO_COMM, cia301.RPDO_MAP, node.rpdo, cia301.RPDO1_BASE)
        node.tpdo.map = type(node.tpdo.map)(cia301.TPDO_COMM, cia301.TPDO_MAP, node.tpdo, cia301.TPDO1_BASE)
    done: set[tuple[bool, int]] = set()
    for p in pdos:
        receive = cia301.is_receive_pdo_parameter(p.comm)
        number = p.comm - (cia301.RPDO_COMM if receive else cia301.TPDO_COMM) + 1
        maps = node.rpdo.map if receive else node.tpdo.map
        if number not in numbers[receive] or number not in maps:
            if p.enabled:
                raise sdo.fail(f"map {p.name}", f"the drive has no {p.name} "
                               f"({object_name(p.comm, cia301.PDO_COB_ID_SUB)} is not in its dictionary)")
            continue
        done.add((receive, number))
        pdo = maps[number]
        reported = learn_cob_id(sdo, pdo, p.name)
        if p.enabled:
            _map(sdo, pdo, p)
        else:
            _disable(sdo, pdo, reported, p.name)
    for receive, kind in ((True, "RPDO"), (False, "TPDO")):
        maps = node.rpdo.map if receive else node.tpdo.map
        for number in numbers[receive]:
            if (receive, number) not in done and number in maps:
                name = f"{kind}{number}"
                _disable(sdo, maps[number], learn_cob_id(sdo, maps[number], name), name)
    return len(numbers[True]), len(numbers[False])


def learn_cob_id(sdo: DriveSdo, pdo: PdoMap, name: str) -> int:
    """Read the PDO's COB-ID as the drive reports it (what ``PdoMap.read`` does for it); returns the raw value."""
    raw = sdo.read_var(f"read {name} COB-ID", pdo.com_record[cia301.PDO_COB_ID_SUB].od)
    pdo.cob_id = raw & ~(cia301.COB_INVALID | cia301.COB_NO_RTR | cia301.COB_EXTENDED)
    pdo.enabled = not raw & cia301.COB_INVALID
    pdo.rtr_allowed = not raw & cia301.COB_NO_RTR
    return raw


def _map(sdo: DriveSdo, pdo: PdoMap, p: pdomap.Pdo) -> None:
    """canopen's mapping procedure for ``p``: the predefined COB-ID (bit 30 as reported), transmission type 1."""
    pdo.clear()
    for entry in p.entries or ():
        index, sub, _ = cia301.unmapping(entry)
        if pdo.add_variable(index, sub) is None:  # checked before: only a dictionary changed under us
            raise sdo.fail(f"map {p.name}", f"{object_name(index, sub)} is not in the drive's dictionary")
    pdo.cob_id = p.cob_id
    pdo.trans_type = cia301.TRANSMISSION_SYNC
    pdo.enabled = True
    with sdo.step(f"map {p.name}"):
        try:
            pdo.save()
        except SdoAbortedError as e:
            if e.code not in (cia301.ABORT_CANNOT_MAP, cia301.ABORT_PDO_LENGTH):
                raise
            objects = ", ".join(object_name(*cia301.unmapping(x)[:2]) for x in p.entries or ())
            raise sdo.fail(f"map {p.name}", f"the drive refuses to map {objects} (SDO abort {abort_text(e.code)}): "
                           f"{LINK_HINT}") from None


def _disable(sdo: DriveSdo, pdo: PdoMap, reported: int, name: str) -> None:
    """Only bit 31 set on the COB-ID the drive reports (bits 29, 30 and the id kept); nothing if already so."""
    pdo.enabled = False
    if reported & cia301.COB_INVALID:
        return
    sdo.write_var(f"disable {name}", pdo.com_record[cia301.PDO_COB_ID_SUB].od, reported | cia301.COB_INVALID)
