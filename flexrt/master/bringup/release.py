"""Leaving the drive safe after a run: its heartbeat consumer disarmed, NMT pre-operational.

Bring-up arms the drive's watch on the master's heartbeat (0x1016 sub n). A run that ends with it armed leaves a
real drive to fault on heartbeat loss a consumer time after the master stops (~300 ms), and the next run then fails
at enabling. So every exit path ends with :func:`release_drive` (or, while the bring-up session still has its bus,
:meth:`~flexrt.master.bringup.session.DriveSession.close`): one master heartbeat (the consumer's timer restarts, so that
the disarm wins the race against it), 0x1016 sub n = 0 over SDO, NMT pre-operational (PDOs off, SDO still served).

It is best effort and bounded: it runs in a daemon thread joined for at most ``timeout`` [s] (a dead bus or a hung
send never holds the exit), never raises, and returns what went wrong as one line (None: done).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable

import can
import canopen

from flexrt.master.bringup.heartbeater import heartbeat_frame
from flexrt.protocol import cia301


def disarm(network: canopen.Network, node: canopen.RemoteNode, master_id: int, sub: int | None) -> None:
    """On a connected ``network``: a master heartbeat, 0x1016:``sub`` = 0 (if armed), NMT pre-operational."""
    network.bus.send(heartbeat_frame(master_id))
    if sub is not None:
        node.sdo.download(cia301.OD_CONSUMER_HEARTBEAT, sub, (0).to_bytes(4, "little"))
    node.nmt.send_command(cia301.NMT_PRE_OPERATIONAL)


def release_drive(open_bus: Callable[[], can.BusABC], node_id: int, master_id: int, sub: int | None,
                  sdo_timeout: float, timeout: float) -> str | None:
    """Open an SDO path with ``open_bus()``, :func:`disarm`, close; None when done, else why not (one line)."""
    outcome: list[str | None] = []

    def work() -> None:
        network: canopen.Network | None = None
        try:
            network = canopen.Network(open_bus())
            network.NOTIFIER_CYCLE = 0.1
            node = canopen.RemoteNode(node_id, canopen.ObjectDictionary())
            node.sdo.RESPONSE_TIMEOUT = sdo_timeout
            node.sdo.MAX_RETRIES = 1
            network.add_node(node)
            network.connect()
            disarm(network, node, master_id, sub)
            outcome.append(None)
        except Exception as e:  # noqa: BLE001 - reported, never raised: the run's own error comes first
            outcome.append(f"{type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}")
        finally:
            if network is not None:
                with contextlib.suppress(Exception):
                    network.disconnect()

    thread = threading.Thread(target=work, name="flexrt-release-drive", daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        return f"no answer within {timeout:g} s"
    return outcome[0] if outcome else "not done"
