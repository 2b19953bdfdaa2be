"""Typed SDO access to the drive through its dictionary, in named bring-up steps that fail in one line.

:class:`DriveSdo` reads and writes an object as the drive's dictionary types it
(:mod:`flexrt.master.bringup.dictionary`, canopen's ``SdoVariable``); an object the drive lacks is either a one-line
:class:`~flexrt.errors.BringUpError` (:meth:`DriveSdo.require`: ``bring-up step 'NAME': 0x6076:0 ... is not in the
drive's dictionary: HINT``) or a skip, kept as a note for the run's report (:meth:`DriveSdo.optional`). Every failure
inside :meth:`DriveSdo.step` - SDO abort, SDO timeout, CAN error, a value the type cannot hold - becomes ``bring-up step
'NAME': reason``.
"""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Callable, Iterator

import can
import canopen
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoVariable

from flexrt.errors import BringUpError
from flexrt.master.bringup.dictionary import DriveDictionary, object_name
from flexrt.protocol import cia301

_ABORT_TEXT = {cia301.ABORT_NO_OBJECT: "object does not exist", cia301.ABORT_NO_SUBINDEX: "sub-index does not exist",
               cia301.ABORT_CANNOT_MAP: "object cannot be mapped to the PDO",
               cia301.ABORT_PDO_LENGTH: "the mapped objects exceed the PDO length",
               cia301.ABORT_VALUE_RANGE: "value range exceeded", cia301.ABORT_VALUE_HIGH: "value too high",
               cia301.ABORT_DEVICE_STATE: "not in the present device state",
               cia301.ABORT_UNSUPPORTED: "unsupported access"}


def abort_text(code: int) -> str:
    """``0x06040041 (object cannot be mapped to the PDO)``."""
    meaning = _ABORT_TEXT.get(code)
    return f"0x{code:08X}" + (f" ({meaning})" if meaning else "")


def fits(var: ODVariable, value: int) -> bool:
    """``value`` within the object's LowLimit / HighLimit (where its EDS gives them)."""
    return (var.min is None or value >= var.min) and (var.max is None or value <= var.max)


class DriveSdo:
    """SDO access to ``node`` through ``dictionary``; ``timeout`` [s] per SDO response (it is in the messages).

    :attr:`notes` collects what bring-up skipped and why (one line each). :attr:`planned`: values bring-up will
    have written by the time it checks them (``drive.sdo``), by (index, sub); a read-only caller (``flexrt probe``)
    sets it so that it judges the drive as bring-up will, and a read of such an object notes what the drive holds.
    """

    def __init__(self, node: canopen.RemoteNode, dictionary: DriveDictionary, timeout: float,
                 silence: Callable[[], str] | None = None) -> None:
        self.node = node
        self.dictionary = dictionary
        self.timeout = timeout
        self.silence = silence  # the likely cause of an SDO timeout (:class:`~flexrt.master.bringup.buswatch.BusWatch`)
        self.notes: list[str] = []
        self.planned: dict[tuple[int, int], int] = {}

    # ------------------------------------------------------------------ steps and their failures

    @contextlib.contextmanager
    def step(self, name: str) -> Iterator[None]:
        """Turn any failure inside into ``BringUpError("bring-up step 'NAME': reason")``."""
        try:
            yield
        except BringUpError:
            raise
        except canopen.SdoAbortedError as e:
            raise self.fail(name, f"SDO abort {abort_text(e.code)}") from None
        except canopen.SdoCommunicationError as e:
            reason = (f"SDO timeout after {self.timeout:g} s" if "No SDO response" in str(e)
                      else f"SDO error: {e}")
            if self.silence is not None and "No SDO response" in str(e):
                reason += f" ({self.silence()})"
            raise self.fail(name, reason) from None
        except (can.CanError, OSError) as e:
            raise self.fail(name, f"CAN error: {e}") from None
        except (struct.error, KeyError, ValueError, TypeError) as e:
            raise self.fail(name, f"{type(e).__name__}: {e}") from None

    @staticmethod
    def fail(name: str, reason: str) -> BringUpError:
        return BringUpError(f"bring-up step '{name}': {reason}")

    def note(self, text: str) -> None:
        self.notes.append(text)

    # ------------------------------------------------------------------ existence

    def find(self, name: str, index: int, sub: int = 0, data_type: int | None = None) -> ODVariable | None:
        """The object or None; learning it over SDO happens inside step ``name``."""
        with self.step(name):
            return self.dictionary.variable(index, sub, data_type)

    def require(self, name: str, index: int, sub: int = 0, hint: str = "", what: str = "",
                data_type: int | None = None) -> ODVariable:
        """The object; absent: ``bring-up step 'NAME': 0xIIII:S WHAT is not in the drive's dictionary: HINT``."""
        var = self.find(name, index, sub, data_type)
        if var is None:
            label = f"{object_name(index, sub)} {what}".strip()
            raise self.fail(name, f"{label} is not in the drive's dictionary{self._where()}" + (f": {hint}" if hint
                                                                                               else ""))
        return var

    def optional(self, name: str, index: int, sub: int = 0, what: str = "", consequence: str = "not written",
                 data_type: int | None = None) -> ODVariable | None:
        """The object, or None after noting ``0xIIII:S WHAT not on the drive: CONSEQUENCE``."""
        var = self.find(name, index, sub, data_type)
        if var is None:
            self.note(f"{object_name(index, sub)} {what} not on the drive: {consequence}".replace("  ", " "))
        return var

    def _where(self) -> str:
        return f" ({self.dictionary.path.rsplit('/', 1)[-1]})" if self.dictionary.path else " (none over SDO)"

    # ------------------------------------------------------------------ values

    def read(self, name: str, index: int, sub: int = 0, what: str = "", hint: str = "") -> int:
        """The object's value (an absent one fails as :meth:`require` does)."""
        return self.read_var(name, self.require(name, index, sub, hint, what))

    def read_var(self, name: str, var: ODVariable) -> int:
        with self.step(name):
            value = int(SdoVariable(self.node.sdo, var).raw)
        planned = self.planned.get((var.index, var.subindex))
        if planned is None or planned == value:
            return value
        self.note(f"{object_name(var.index, var.subindex)} is {value} on the drive; judged as {planned}, the value "
                  "drive.sdo writes at bring-up")
        return planned

    def write(self, name: str, index: int, sub: int, value: int, what: str = "", hint: str = "") -> None:
        """Download ``value`` as the dictionary types the object (an absent one fails as :meth:`require` does)."""
        self.write_var(name, self.require(name, index, sub, hint, what), value)

    def write_var(self, name: str, var: ODVariable, value: int) -> None:
        """Download ``value``; one outside the limits the drive's EDS gives the object fails before any SDO."""
        if not fits(var, value):
            raise self.fail(name, f"{value} is outside {var.min}..{var.max}, the range the drive's EDS allows "
                            f"{object_name(var.index, var.subindex)}")
        with self.step(name):
            SdoVariable(self.node.sdo, var).raw = value

    def download(self, name: str, index: int, sub: int, data: bytes) -> None:
        """A raw download (an object the dictionary does not type, e.g. ``drive.sdo`` without a file)."""
        with self.step(name):
            self.node.sdo.download(index, sub, data)
