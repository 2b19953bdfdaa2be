"""Emulated CiA 402 servo drive (cyclic synchronous torque) with the flexible-joint plant behind it.

Modules: ``od`` (EDS, object store, SDO server), ``statemachine`` (CiA 402 device control), ``nmt`` (NMT slave,
heartbeats), ``pdo`` (mapping rules and layouts), ``axis`` (plant, brake, encoders, torque stage), ``record``
(per-SYNC record), ``drive`` (the node), ``testing`` (lockstep helpers), ``__main__`` (the process).
"""

from emulator.drive import DriveCounters, DriveNode
from emulator.od import EDS_PATH

__all__ = ["EDS_PATH", "DriveCounters", "DriveNode"]
