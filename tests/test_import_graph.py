"""The hydro_* modules import one another without a circle, and the ``hydro`` command is the top:
it imports its subcommand modules (cli.COMMANDS), none of them imports it.

Every absolute import of a hydro_* module is an edge, the ones inside functions too (a lazy
import still closes a circle, only later) and those under ``if TYPE_CHECKING:`` (a type-only
circle is still two modules that cannot be read apart); ``import a.b`` and ``from a import b``
name module a.b where it exists. A cycle is reported with its modules in order.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

from test_dependencies import PACKAGES, REPO


def modules() -> dict[str, Path]:
    """Dotted module name -> source file, for every module of every package."""
    found: dict[str, Path] = {}
    for package in PACKAGES:
        root = REPO / package
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def run_time_nodes(tree: ast.AST) -> list[ast.AST]:
    """The nodes of ``tree`` outside ``if TYPE_CHECKING:`` blocks."""
    found: list[ast.AST] = []
    todo = [tree]
    while todo:
        node = todo.pop()
        found.append(node)
        if isinstance(node, ast.If) and ast.unparse(node.test).endswith("TYPE_CHECKING"):
            todo.extend(node.orelse)
            continue
        todo.extend(ast.iter_child_nodes(node))
    return found


def import_graph() -> dict[str, set[str]]:
    """Module -> the hydro_* modules it imports (anywhere in it, type-only imports included)."""
    known = modules()
    graph: dict[str, set[str]] = {name: set() for name in known}
    for name, path in known.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                targets = [f"{node.module}.{alias.name}" for alias in node.names]
                targets = [t if t in known else node.module for t in targets]
            graph[name].update(t for t in targets if t in known and t != name)
    return graph


def cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (its modules, the first repeated at the end), or None."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for target in sorted(graph[node]):
            if state.get(target) == 1:
                return path[path.index(target):] + [target]
            if target not in state and (found := visit(target)) is not None:
                return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (found := visit(start)) is not None:
            return found
    return None


def test_no_import_circle() -> None:
    found = cycle(import_graph())
    assert found is None, "import circle: " + " -> ".join(found or [])


def test_the_cycle_finder_finds_a_circle() -> None:
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert cycle({"a": {"b"}, "b": set()}) is None


def test_the_command_imports_its_subcommands_never_the_reverse() -> None:
    from hydro_bringup import cli

    graph = import_graph()
    importers = sorted(name for name, targets in graph.items() if "hydro_bringup.cli" in targets)
    assert importers == []
    for name, module in cli.COMMANDS.items():
        assert importlib.import_module(module).SUBCOMMAND.name == name


NODE_PACKAGES = ("hydro_plant", "hydro_observer", "hydro_controller")


def test_no_node_package_imports_another_node_module() -> None:
    """A node package may use another's cores (the plant's nominal model) but never its node:
    what the nodes share is the node runtime, hydro_node_common."""
    graph = import_graph()
    reach_ins = sorted(
        f"{name} -> {target}"
        for name, targets in graph.items() if name.split(".")[0] in NODE_PACKAGES
        for target in targets
        if target.split(".")[0] in NODE_PACKAGES and target.split(".")[0] != name.split(".")[0]
        and target.split(".")[-1] == "node")
    assert reach_ins == []


def test_the_contract_imports_neither_the_runtime_nor_the_nodes() -> None:
    graph = import_graph()
    upward = sorted(f"{name} -> {target}" for name, targets in graph.items()
                    if name.startswith("hydro_msgs_py") for target in targets
                    if not target.startswith("hydro_msgs_py"))
    assert upward == []


def test_a_node_package_takes_only_pure_cores_from_another() -> None:
    """What a node package takes from another is a core: a module that imports neither rclpy
    nor the node runtime (the shared run settings live in hydro_node_common.run_parameters)."""
    known = modules()
    graph = import_graph()

    def runtime_bound(module: str) -> bool:
        tree = ast.parse(known[module].read_text())
        names = {alias.name.split(".")[0] for node in run_time_nodes(tree)
                 if isinstance(node, ast.Import) for alias in node.names}
        names |= {node.module.split(".")[0] for node in run_time_nodes(tree)
                  if isinstance(node, ast.ImportFrom) and node.module and node.level == 0}
        return bool(names & {"rclpy", "hydro_node_common"})

    reach_ins = sorted(
        f"{name} -> {target}"
        for name, targets in graph.items() if name.split(".")[0] in NODE_PACKAGES
        for target in targets
        if target.split(".")[0] in NODE_PACKAGES and target.split(".")[0] != name.split(".")[0]
        and runtime_bound(target))
    assert reach_ins == []


DESIGN = REPO / "docs" / "design.md"
LAYERS_MARK = "<!-- the layers, top first: tests/test_import_graph.py reads this block -->"


def design_layers(text: str) -> list[tuple[str, list[str]]]:
    """The layers of docs/design.md's block, top first: (label, module names)."""
    block = text.split(LAYERS_MARK, 1)[1].split("```", 2)[1]
    layers = []
    for line in block.splitlines()[1:]:  # the first line is the fence's language
        if line.strip():
            label, names = re.split(r"\s{2,}", line.strip(), maxsplit=1)
            layers.append((label, [n.strip() for n in names.split(",")]))
    return layers


def layer_of(module: str, layers: list[tuple[str, list[str]]]) -> int | None:
    """The index of the layer whose longest matching name covers ``module`` (0: the top)."""
    best: tuple[int, int] | None = None
    for index, (_, names) in enumerate(layers):
        for name in names:
            if (module == name or module.startswith(name + ".")) and \
                    (best is None or len(name) > best[0]):
                best = (len(name), index)
    return None if best is None else best[1]


def test_the_design_doc_places_every_module_and_no_import_goes_up() -> None:
    """docs/design.md's picture of the layers is the code's: every module in one layer, and
    each import to the importer's own layer or one below it."""
    layers = design_layers(DESIGN.read_text(encoding="utf-8"))
    graph = import_graph()
    unplaced = sorted(m for m in graph if layer_of(m, layers) is None)
    assert unplaced == [], f"docs/design.md places no layer for {unplaced}"
    upward = sorted(
        f"{name} ({layers[a][0]}) -> {target} ({layers[b][0]})"
        for name, targets in graph.items() for target in targets
        if (a := layer_of(name, layers)) is not None and (b := layer_of(target, layers))
        is not None and b < a)
    assert upward == [], "imports up the layers of docs/design.md: " + "; ".join(upward)


def test_the_layer_check_sees_an_upward_import() -> None:
    layers = design_layers(f"{LAYERS_MARK}\n```text\ntop     a\nbottom  b, a.low\n```\n")
    assert layers == [("top", ["a"]), ("bottom", ["b", "a.low"])]
    assert (layer_of("a.x", layers), layer_of("a.low.y", layers), layer_of("c", layers)) == \
        (0, 1, None)


def test_the_two_runners_share_only_through_rig() -> None:
    """The topic graph's runner (running/) and the composed rig (composed/) import nothing of
    each other: what both use lives in hydro_bringup.rig."""
    graph = import_graph()
    runners = ("hydro_bringup.running", "hydro_bringup.composed")
    across = sorted(
        f"{name} -> {target}" for name, targets in graph.items() for target in targets
        for mine, other in (runners, runners[::-1])
        if name.startswith(mine + ".") and target.startswith(other + "."))
    assert across == []
