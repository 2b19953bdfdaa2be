"""Layering: the pure core (model/, control/, sim/) never reaches the bus side or python-can.

Every module of the three packages is read with ``ast`` (imports anywhere, also inside functions, and
``importlib.import_module("...")`` with a literal name), and so is every flexrt module they import, transitively
(``flexrt.config``, ``flexrt.errors``, ``flexrt.ops``, ...): a forbidden import two hops away counts too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CORE = ("flexrt.model", "flexrt.control", "flexrt.sim")
FORBIDDEN = ("can", "flexrt.master", "flexrt.bus", "flexrt.app", "flexrt.protocol", "flexrt.rt", "emulator")


def _module_path(name: str) -> Path | None:
    base = ROOT.joinpath(*name.split("."))
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


def _package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def imports_of(name: str) -> set[str]:
    """Absolute names of every module that module ``name`` imports, wherever in its source."""
    path = _module_path(name)
    assert path is not None, name
    package = _package_of(name, path)
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            found.add(mod)
            # `from flexrt.control import laws` imports the submodule flexrt.control.laws
            found.update(f"{mod}.{a.name}" for a in node.names if _module_path(f"{mod}.{a.name}"))
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and getattr(node.func, "attr", getattr(node.func, "id", None)) in ("import_module", "__import__")):
            found.add(node.args[0].value)
    return found


def _parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def core_modules() -> list[str]:
    out = []
    for pkg in CORE:
        for p in sorted(ROOT.joinpath(*pkg.split(".")).rglob("*.py")):
            rel = p.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out.append(".".join(parts))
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
                if mod.split(".")[0] == "flexrt" and mod not in seen and _module_path(mod):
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
    monkeypatch.setattr(f"{__name__}._module_path", lambda name: mod if name == "probe" else None)
    assert {"can", "flexrt.master"} <= imports_of("probe")
    assert forbidden_reach("probe") == ["probe -> can", "probe -> flexrt.master"]


@pytest.mark.parametrize("module", core_modules())
def test_core_module_never_reaches_the_bus_side(module: str) -> None:
    assert forbidden_reach(module) == []
