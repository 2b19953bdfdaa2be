"""The package layout is the design: imports between packages follow the data path, with no cycle.

Every import counts, including those inside functions. Nodes are flexrt's sub-packages (``flexrt.master``, ...),
its top-level modules (``flexrt.config``, ...) and ``emulator``.
"""

from __future__ import annotations

import ast

from tests.support.imports import ROOT, imports_of, module_name

SIZE_LIMIT = 300  # lines: a smell detector; a longer module is one concept whose docstring says why it stays whole
LONG_REASON = "One concept, over 300 lines:"  # the docstring's sentence that says why


def _node(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] == "emulator":
        return "emulator"
    if parts[0] != "flexrt":
        return None
    if len(parts) == 1:
        return "flexrt"
    sub = ROOT / "flexrt" / parts[1]
    return f"flexrt.{parts[1]}" if sub.is_dir() or (ROOT / "flexrt" / f"{parts[1]}.py").exists() else None


def package_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in sorted([*(ROOT / "flexrt").rglob("*.py"), *(ROOT / "emulator").rglob("*.py")]):
        src = _node(module_name(path))
        assert src is not None
        deps = graph.setdefault(src, set())
        for mod in imports_of(module_name(path)):
            dst = _node(mod)
            if dst is not None and dst != src and dst != "flexrt":
                deps.add(dst)
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (found := visit(m)):
                return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_no_import_cycle_between_packages() -> None:
    cycle = _cycle(package_graph())
    assert cycle is None, " -> ".join(cycle or [])


def test_the_cycle_detector_finds_a_planted_cycle() -> None:
    graph = package_graph()
    graph.setdefault("flexrt.protocol", set()).add("flexrt.master")  # master imports protocol already
    assert _cycle(graph) is not None


def test_the_controller_never_imports_the_emulator() -> None:
    graph = package_graph()
    offenders = sorted(n for n, deps in graph.items() if n.startswith("flexrt") and "emulator" in deps)
    assert offenders == []


def test_protocol_facts_depend_on_nothing_of_the_project() -> None:
    assert package_graph()["flexrt.protocol"] == set()


def test_the_data_path_layers() -> None:
    """Each package imports only what lies before it on the data path (protocol and model first, app last)."""
    allowed = {
        "flexrt.protocol": set(),
        "flexrt.rt": set(),
        "flexrt.ops": set(),
        "flexrt.errors": set(),
        "flexrt.config": {"flexrt.errors"},
        "flexrt.model": {"flexrt.ops", "flexrt.config", "flexrt.errors"},
        "flexrt.control": {"flexrt.model", "flexrt.ops", "flexrt.config", "flexrt.errors"},
        "flexrt.sim": {"flexrt.control", "flexrt.model", "flexrt.ops", "flexrt.config", "flexrt.errors"},
        "flexrt.tune": {"flexrt.sim", "flexrt.config", "flexrt.errors", "flexrt.rt"},
        "flexrt.bus": {"flexrt.config", "flexrt.errors", "flexrt.rt"},
        "flexrt.recording": {"flexrt.protocol", "flexrt.errors"},
        "flexrt.master": {"flexrt.protocol", "flexrt.model", "flexrt.rt", "flexrt.bus", "flexrt.config",
                          "flexrt.errors", "flexrt.ops", "flexrt.control", "flexrt.recording"},
        "emulator": {"flexrt.protocol", "flexrt.model", "flexrt.config", "flexrt.errors", "flexrt.ops",
                     "flexrt.recording"},
    }
    graph = package_graph()
    wrong = {n: sorted(graph[n] - ok) for n, ok in allowed.items() if graph.get(n, set()) - ok}
    assert wrong == {}


def test_a_long_module_says_why_it_is_one() -> None:
    """A module over SIZE_LIMIT lines is split on a seam, or its docstring says why it is one concept."""
    paths = [*(ROOT / "flexrt").rglob("*.py"), *(ROOT / "emulator").rglob("*.py")]
    long = [p for p in paths if len(p.read_text().splitlines()) > SIZE_LIMIT]
    silent = sorted(str(p.relative_to(ROOT)) for p in long if LONG_REASON not in (ast.get_docstring(
        ast.parse(p.read_text())) or ""))
    assert silent == []


def _modules_under(package: str) -> list[str]:
    return [module_name(p) for p in sorted((ROOT / package.replace(".", "/")).rglob("*.py"))]


def _imports_into(package: str, src: str) -> set[str]:
    """The modules of ``package`` that module ``src`` imports (``from package import mod`` counts as the module)."""
    return {m for m in imports_of(src) if m == package or m.startswith(package + ".")}


def test_bringup_and_the_cycle_are_rooms_with_no_door() -> None:
    """Bring-up raises at set-up, the cycle counts: neither imports the other (both may use master's pdomap and
    records); only flexrt run and the tools above it join them."""
    crossings = {src: sorted(_imports_into(other, src))
                 for room, other in (("flexrt.master.bringup", "flexrt.master.cycle"),
                                     ("flexrt.master.cycle", "flexrt.master.bringup"))
                 for src in _modules_under(room) if _imports_into(other, src)}
    assert crossings == {}


def test_the_campaign_is_imported_only_by_the_faults_command() -> None:
    outside = [m for p in ("flexrt", "emulator") for m in _modules_under(p) if not m.startswith("flexrt.app.campaign")]
    users = sorted(m for m in outside if _imports_into("flexrt.app.campaign", m))
    assert users == ["flexrt.commands.faults"]


def test_the_room_checks_see_imports() -> None:
    """The checks above can fail: the cycle's loop imports master's records, and flexrt run imports both rooms."""
    assert _imports_into("flexrt.master", "flexrt.master.cycle.loop") >= {"flexrt.master.records"}
    run = imports_of("flexrt.app.run")
    assert any(m.startswith("flexrt.master.bringup") for m in run) and any(m.startswith("flexrt.master.cycle")
                                                                          for m in run)
