"""Layering: the pure core (model/, control/, sim/) never reaches the bus side or python-can.

Every module of the three packages is read with ``ast`` (imports anywhere, also inside functions, and
``importlib.import_module("...")`` with a literal name), and so is every flexrt module they import, transitively
(``flexrt.config``, ``flexrt.errors``, ``flexrt.ops``, ...): a forbidden import two hops away counts too.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.support import imports
from tests.support.imports import imports_of, module_name

ROOT = imports.ROOT
CORE = ("flexrt.model", "flexrt.control", "flexrt.sim")
FORBIDDEN = ("can", "flexrt.master", "flexrt.bus", "flexrt.app", "flexrt.protocol", "flexrt.rt", "emulator")


def _parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def core_modules() -> list[str]:
    out = []
    for pkg in CORE:
        out.extend(module_name(p) for p in sorted(ROOT.joinpath(*pkg.split(".")).rglob("*.py")))
    return out


def forbidden_reach(start: str) -> list[str]:
    """Import chains from ``start`` to a forbidden module, through flexrt's own modules."""
    chains: list[str] = []
    seen = {start}
    todo = [(start, [start])]
    while todo:
        name, chain = todo.pop()
        for imp in sorted(imports_of(name)):
            if any(imp == f or imp.startswith(f + ".") for f in FORBIDDEN):
                chains.append(" -> ".join([*chain, imp]))
                continue
            for mod in [*_parents(imp), imp]:
                if mod.split(".")[0] == "flexrt" and mod not in seen and imports.module_path(mod):
                    seen.add(mod)
                    todo.append((mod, [*chain, mod]))
    return chains


def test_the_walk_sees_every_core_module_and_its_flexrt_imports() -> None:
    mods = core_modules()
    assert {"flexrt.model.plant", "flexrt.control.runtime", "flexrt.sim.closed_loop"} <= set(mods)
    assert "flexrt.config" in imports_of("flexrt.control.runtime")
    assert "flexrt.model.plant" in imports_of("flexrt.control.laws")


def test_the_walk_would_catch_a_bus_import(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    src = "def late():\n    import can\n    from flexrt.master import loop\n"
    mod = tmp_path / "probe.py"
    mod.write_text(src)
    monkeypatch.setattr(imports, "module_path", lambda name: mod if name == "probe" else None)
    assert {"can", "flexrt.master"} <= imports_of("probe")
    assert forbidden_reach("probe") == ["probe -> can", "probe -> flexrt.master"]


@pytest.mark.parametrize("module", core_modules())
def test_core_module_never_reaches_the_bus_side(module: str) -> None:
    assert forbidden_reach(module) == []
