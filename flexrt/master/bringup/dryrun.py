"""``flexrt run --dry-run``: the whole bring-up but the NMT start, then the drive left as it was found.

Contract of :func:`rehearse` (docs/design.md, "flexrt run --dry-run"):

1. no NMT reset communication: it would put the drive's communication objects back to their stored values, which
   cannot be undone. The NMT state found is the drive's heartbeat's (0x1017 read first; with 0x1017 = 0 it is set
   to ``drive.heartbeat_ms`` for the look, and restored with the rest). A drive found operational or stopped is put
   pre-operational, since CiA 301 allows PDO parameter writes only there;
2. the bring-up's checks and writes (:meth:`~flexrt.master.bringup.session.DriveSession.configure`, a drive in Fault not
   reset), each write journalled with the value found before it (:class:`~flexrt.master.bringup.journal.WriteJournal`);
3. whatever happened in 2 (a failure, Ctrl-C): every written object restored (reverse order, PDOs not valid first),
   the heartbeat consumer 0x1016 included; where the drive refuses a communication object's restore (a PDO found
   valid with nothing mapped), NMT reset communication reloads its stored ones and what still differs is written
   again (:func:`_reload`); the master's heartbeat stopped, and NMT back to the state found (operational: start;
   stopped: stop; pre-operational: left so). Nothing is ever enabled: no SYNC, no PDO.

The report says what a run would write (each object: value found -> value written) and what could not be restored;
a bring-up failure is kept in it (:meth:`DryRunReport.failure`, raised by the command after the summary), anything
else (Ctrl-C) is re-raised after the restore.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

from flexrt.errors import BringUpError
from flexrt.master.bringup import faultreset
from flexrt.master.bringup.dictionary import object_name
from flexrt.master.bringup.journal import WriteJournal, Written, as_int
from flexrt.master.bringup.session import DriveInfo, DriveSession
from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c

STATE_LOOK_PERIODS = 2.5  # heartbeat periods awaited for the drive's state (plus the SDO timeout)
COMMUNICATION = (0x1000, 0x1FFF)  # CiA 301's communication profile area: what NMT reset communication reloads


@dataclass
class DryRunReport:
    """What the dry run found, would write and left: ``nmt_found`` / ``nmt_left`` are heartbeat codes (None: not
    known), ``writes`` in the order of first write, ``problems`` what was not restored (one line each)."""

    nmt_found: int | None = None
    nmt_left: int | None = None
    writes: list[Written] = field(default_factory=list)
    restored: int = 0
    info: DriveInfo | None = None
    error: BringUpError | None = None
    notes: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def as_found(self) -> bool:
        return not self.problems and self.nmt_left == self.nmt_found

    def failure(self) -> BringUpError | None:
        """What ``flexrt run --dry-run`` ends with: the bring-up's own error, or one if the drive is not as found."""
        if self.error is not None or not self.problems:
            return self.error
        return BringUpError(f"dry run: {len(self.problems)} objects not restored, the drive is not as it was found")

    def lines(self) -> list[str]:
        """The summary ``flexrt run --dry-run`` prints."""
        found, left = _state(self.nmt_found), _state(self.nmt_left)
        out = [f"dry run: bring-up {'checked' if self.error is None else 'failed'} up to NMT start, "
               f"{len(self.writes)} objects written and {self.restored} restoring writes; NMT found {found}, "
               f"left {left}"]
        out += [f"  would write {w.name:<9} = 0x{as_int(w.value) or 0:X} (found "
                + ("unreadable" if w.before is None else f"0x{as_int(w.before):X}") + ")" for w in self.writes]
        out += [f"  note: {n}" for n in self.notes]
        out += [f"  NOT RESTORED: {p}" for p in self.problems]
        out.append("dry run: the drive is as it was found" if self.as_found else
                   "dry run: the drive is NOT as it was found (see above)")
        return out


def _state(code: int | None) -> str:
    return "unknown" if code is None else cia301.HB_STATE_NAMES.get(code, f"0x{code:02X}")


class _StateWatch:
    """The drive's NMT state from its heartbeats (toggle bit cleared), as the session's canopen node sees them."""

    def __init__(self, session: DriveSession) -> None:
        self._event = threading.Event()
        self.state: int | None = None
        session.node.nmt.add_heartbeat_callback(self._on_heartbeat)

    def _on_heartbeat(self, state: int) -> None:
        self.state = state
        self._event.set()

    def next(self, timeout: float) -> int | None:
        """The state of the next heartbeat within ``timeout`` [s], else None."""
        self._event.clear()
        return self.state if self._event.wait(timeout) else None


def rehearse(session: DriveSession) -> DryRunReport:
    """The dry run on ``session``'s drive (module docstring); a bring-up failure is the report's ``error``."""
    report = DryRunReport()
    sdo, nmt = session.sdo, session.node.nmt
    watch = _StateWatch(session)
    journal = WriteJournal(session.node.sdo)
    try:
        report.nmt_found = _look(session, watch, journal, report)
        _not_driven(session)
        if report.nmt_found != cia301.HB_PRE_OPERATIONAL:
            with sdo.step("NMT pre-operational"):
                nmt.send_command(cia301.NMT_PRE_OPERATIONAL)
        report.info = session.configure(dry=True)
        report.notes += sdo.notes
    except BringUpError as e:
        report.error = e
        report.notes += [n for n in sdo.notes if n not in report.notes]
    finally:
        report.writes = journal.written()
        report.restored = journal.restore()
        if any(COMMUNICATION[0] <= index <= COMMUNICATION[1] for index, _ in journal.refused):
            report.restored += _reload(session, journal, report)
        report.problems = journal.problems
        session.consumer_sub = None  # restored as found: close() must not disarm (nor send NMT pre-operational)
        if session.heartbeat is not None:
            session.heartbeat.stop()
            session.heartbeat = None
        report.nmt_left = _leave(session, report.nmt_found, report)
    return report


def _look(session: DriveSession, watch: _StateWatch, journal: WriteJournal, report: DryRunReport) -> int | None:
    """The NMT state found: 0x1017 read (an SDO answer also says the drive is not stopped), a heartbeat awaited."""
    sdo, cfg = session.sdo, session.cfg
    name = "read 0x1017 producer heartbeat"
    var = sdo.require(name, cia301.OD_PRODUCER_HEARTBEAT, 0, "the control loop watches the drive's heartbeat",
                      "producer heartbeat time")
    try:
        period_ms = sdo.read_var(name, var)
    except BringUpError:  # no SDO in NMT stopped: its heartbeat says so, and pre-operational serves SDO again
        if watch.next(cfg.supervision.bootup_timeout) != cia301.HB_STOPPED:
            raise
        session.node.nmt.send_command(cia301.NMT_PRE_OPERATIONAL)
        sdo.read_var(name, var)
        return cia301.HB_STOPPED
    if period_ms == 0:  # no heartbeat: one for the look (journalled, so restored to 0)
        period_ms = cfg.drive.heartbeat_ms
        sdo.write_var("write 0x1017 producer heartbeat", var, period_ms)
    state = watch.next(STATE_LOOK_PERIODS * period_ms / 1000.0 + cfg.supervision.sdo_timeout)
    if state == cia301.HB_BOOTUP:  # just booted: pre-operational (CiA 301)
        state = cia301.HB_PRE_OPERATIONAL
    if state is None:
        report.notes.append(f"no heartbeat within {STATE_LOOK_PERIODS:g} periods of 0x1017 = {period_ms} ms: the "
                            "NMT state found is not known, the drive is left pre-operational")
    return state


def _not_driven(session: DriveSession) -> None:
    """A drive in Operation enabled is being driven (another master, another run): the dry run does not take it over
    (NMT pre-operational would end its PDOs under torque)."""
    sw, state = faultreset.state(session.sdo)
    if state in (c.DriveState.OPERATION_ENABLED, c.DriveState.QUICK_STOP_ACTIVE):
        raise session.sdo.fail("drive state", f"the drive is in '{state.value}' (statusword 0x{sw:04X}): another "
                               "master is driving it; stop that first, the dry run does not take a drive over")


def _reload(session: DriveSession, journal: WriteJournal, report: DryRunReport) -> int:
    """The drive refused to restore a communication object by SDO (a PDO found valid with nothing mapped: strict
    stacks, CANopenNode among them, refuse to make such a PDO valid, 0x06090030). NMT reset communication reloads the
    drive's stored communication parameters, where the values found came from unless someone changed them without
    storing; then every written object still not as found is restored again. Returns the writes made."""
    refused = ", ".join(object_name(*k) for k in journal.refused)
    try:
        session.reset_communication()
    except BringUpError as e:
        journal.problems.append(f"{refused}: refused by SDO, and no NMT reset communication either ({e})")
        return 0
    report.notes.append(f"the drive refused to restore {refused} by SDO: NMT reset communication reloaded its stored "
                        f"communication parameters (0x1000-0x1FFF: any held unsaved are at their stored values now), "
                        f"then what still differed was written")
    return journal.restore(journal.differing())


def _leave(session: DriveSession, found: int | None, report: DryRunReport) -> int | None:
    """NMT back to ``found`` (best effort, never raises); returns the state left (None: not known)."""
    command = {cia301.HB_OPERATIONAL: cia301.NMT_START, cia301.HB_STOPPED: cia301.NMT_STOP}.get(found or -1)
    try:
        if command is not None:
            session.node.nmt.send_command(command)
            return found
    except Exception as e:  # noqa: BLE001 - reported: the restore of the objects stands
        report.problems.append(f"NMT {_state(found)} not sent back ({e}): the drive is left pre-operational")
        return cia301.HB_PRE_OPERATIONAL
    return cia301.HB_PRE_OPERATIONAL if found is None or found == cia301.HB_PRE_OPERATIONAL else found

