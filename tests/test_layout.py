"""The package layout is the design: imports between packages follow the data path, with no cycle.

Every import counts, including those inside functions. Nodes are flexrt's sub-packages (``flexrt.master``, ...),
its top-level modules (``flexrt.config``, ...) and ``emulator``.
"""

from __future__ import annotations

from tests.support.imports import ROOT, imports_of, module_name

SIZE_LIMIT = 300  # lines; a longer module must be one concept that cannot be split (named in docs/design.md)
LONG_MODULES: set[str] = set()  # none today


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


def test_modules_stay_small() -> None:
    paths = [*(ROOT / "flexrt").rglob("*.py"), *(ROOT / "emulator").rglob("*.py")]
    long = sorted(str(p.relative_to(ROOT)) for p in paths if len(p.read_text().splitlines()) > SIZE_LIMIT)
    assert set(long) <= LONG_MODULES, long
