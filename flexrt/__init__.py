"""flexrt: observer-based real-time control of a flexible-joint arm over CANopen (CiA 402)."""

__version__ = "0.1.0"
