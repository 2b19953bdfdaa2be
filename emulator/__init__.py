"""Emulated CiA 402 servo drive (cyclic synchronous torque) with the flexible-joint plant behind it.

The drive plays an EDS/DCF: its own ``flexrt_drive.eds`` or a real drive's (``drive.eds``, ``--eds``).

Modules: ``drive`` (the node: bus I/O, the SYNC sequence), ``od`` (the file's object dictionary, object store),
``startup`` (the configuration's values in it, the link encoder's object, the modes the file supports),
``sdo_effects`` (SDO reads, write checks and side effects), ``nmt`` (NMT slave, heartbeat timers) and
``nmt_effects`` (boot-up, NMT commands, resets on the bus), ``pdo`` (the file's PDOs, entries and layouts),
``pdo_rules`` (the rules of writing PDO parameters, with their abort codes) and ``pdo_runtime`` (RPDO reception
and watchdog, TPDO transmission), ``syncclock`` (plant step of a SYNC, SYNC watchdog) over ``syncgrid``, ``emcy``
(0x1001, 0x603F, EMCY frames), ``device`` (CiA 402 device control, torque gate) over ``statemachine``, ``axis``
(plant, brake, encoders, torque stage), ``counters``, ``record`` (per-SYNC record), ``__main__`` (the process).
"""

from emulator.counters import DriveCounters
from emulator.drive import DriveNode
from emulator.od import EDS_PATH

__all__ = ["EDS_PATH", "DriveCounters", "DriveNode"]
