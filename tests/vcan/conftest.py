"""The vcan tier's fixture: skip where vcan0 is absent, fail inside the micro-VM if it is."""

from __future__ import annotations

import pytest

from tests.vcan.vcanlib import CHANNEL, IN_VM, iface_up


@pytest.fixture(scope="module")
def need_vcan() -> None:
    if iface_up(CHANNEL):
        return
    if IN_VM:
        pytest.fail(f"{CHANNEL} is not up inside the vcan VM (scripts/vcan-vm should have created it)")
    pytest.skip(f"no {CHANNEL} here: run via scripts/vcan-vm -- .venv/bin/python -m pytest -m vcan tests/vcan")
