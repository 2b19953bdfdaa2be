"""The emulator's effect classes see the drive node through narrow interfaces (:class:`emulator.nmt_effects.NmtNode`,
:class:`emulator.sdo_effects.SdoNode`): every member they declare is on the real node, of the declared kind, and the
effects reach nothing beyond them."""

from __future__ import annotations

import ast
import inspect
import typing
from pathlib import Path

import pytest

from emulator.nmt_effects import NmtNode
from emulator.sdo_effects import SdoNode
from tests.support.drive import Bench

ROOT = Path(__file__).resolve().parents[2]


def _declared(protocol: type) -> set[str]:
    methods = {n for n, v in vars(protocol).items() if inspect.isfunction(v) and not n.startswith("_")}
    return set(protocol.__annotations__) | methods


def _reached(module: str) -> set[str]:
    """The members of the node an effect module reads: ``node.X`` and ``self._node.X``."""
    tree = ast.parse((ROOT / module).read_text())
    out = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Attribute):
            v = n.value
            if (isinstance(v, ast.Name) and v.id == "node") or (
                    isinstance(v, ast.Attribute) and v.attr == "_node"):
                out.add(n.attr)
    return out


def _namespace() -> dict[str, object]:
    """The names the interfaces' annotations use (imported there for type checking only)."""
    import emulator.drive
    import emulator.od
    import emulator.statemachine

    return {**vars(emulator.drive), **vars(emulator.od), **vars(emulator.statemachine)}


@pytest.mark.parametrize(("protocol", "module"), [(NmtNode, "emulator/nmt_effects.py"),
                                                  (SdoNode, "emulator/sdo_effects.py")])
def test_the_effects_reach_the_node_only_through_their_interface(protocol: type, module: str) -> None:
    bench = Bench(canopen_master=False)
    try:
        node = bench.drive
        hints = typing.get_type_hints(protocol, _namespace())
        declared = _declared(protocol)
        assert declared >= set(hints) and len(declared) >= 10
        for name in declared:
            assert hasattr(node, name), name
            kind = typing.get_origin(hints.get(name)) or hints.get(name)
            if isinstance(kind, type):
                assert isinstance(getattr(node, name), kind), (name, kind)
        assert _reached(module) <= declared, _reached(module) - declared
    finally:
        bench.close()
