"""Error tree. User mistakes and safe stops become one-line messages and a non-zero exit in the CLI."""

from __future__ import annotations


class FlexrtError(Exception):
    """Base of every error flexrt reports to a user (no traceback)."""

    exit_code = 1


class ConfigError(FlexrtError, ValueError):
    """A configuration value is wrong; the message starts with its dotted key path."""

    exit_code = 2


class OutputError(FlexrtError):
    """A file or folder the command must write cannot be created or written; the message names it."""

    exit_code = 2


class BringUpError(FlexrtError):
    """The drive did not come up; the message names the bring-up step that failed."""

    exit_code = 3


class SafetyStop(FlexrtError):
    """A watchdog ended the run (missed samples, drive fault, EMCY, bus error); torque was set to zero."""

    exit_code = 4


class BusError(FlexrtError):
    """The CAN bus could not be opened or failed."""

    exit_code = 5


class HilError(FlexrtError):
    """The bench's orchestration failed: a process did not start, or ended badly."""

    exit_code = 6


class IdentifyError(FlexrtError):
    """``flexrt identify`` got no data it can fit (the excitation did not run, or ran too briefly)."""

    exit_code = 7
