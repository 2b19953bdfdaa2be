"""The CAN bus: resolving ``interface: auto``, the embedded loopback hub, vcan interfaces."""
