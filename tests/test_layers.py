"""The plan of the house: brdf <- {fitting, scenes, export} <- studies <- cli, nothing importing
upwards; only public names crossing packages (a package's subpackages count as packages of
their own); no module importing through its own package's front; no published name that
shadows a module; no import cycle. Every module counts, subpackages included, and so do
imports inside functions (those under ``if TYPE_CHECKING:`` never run and do not)."""

from __future__ import annotations

import ast
import functools
import itertools
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("brdf", "export", "fitting", "scenes", "studies", "cli")
ALLOWED = {
    "brdf": set(),
    "export": {"brdf"},
    "fitting": {"brdf"},
    "scenes": {"brdf", "export"},
    "studies": {"brdf", "export", "fitting", "scenes"},
    "cli": {"brdf", "export", "fitting", "scenes", "studies"},
}


@dataclass(frozen=True)
class Import:
    """One imported module, or one name imported from a module: ``import target`` (name None)
    or ``from target import name``, relative imports resolved."""

    target: str
    name: str | None
    line: int


@functools.cache
def project_modules() -> dict[str, Path]:
    """Module name -> file, for every module of every package (a package is its __init__)."""
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__main__":
                continue
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def package_of(module: str) -> str:
    """The package a module's relative imports start from (a package: itself)."""
    return module if project_modules()[module].name == "__init__.py" else module.rpartition(".")[0]


def _runtime_nodes(tree: ast.AST):
    """Every node of `tree` except the bodies of ``if TYPE_CHECKING:``."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            yield from (n for child in node.orelse for n in (child, *_runtime_nodes(child)))
            continue
        yield node
        yield from _runtime_nodes(node)


@functools.cache
def imports(module: str) -> tuple[Import, ...]:
    """What `module` imports, anywhere in the file (function bodies included)."""
    found = []
    for node in _runtime_nodes(ast.parse(project_modules()[module].read_text())):
        if isinstance(node, ast.Import):
            found += [Import(alias.name, None, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package_of(module).split(".")[: 1 - node.level or None] if node.level else []
            target = ".".join([*base, node.module] if node.module else base)
            found += [Import(target, alias.name, node.lineno) for alias in node.names]
    return tuple(found)


@functools.cache
def published(package: str) -> dict[str, str]:
    """Name -> the module that defines it, of a package's front (`brdf.lazy_names`): read from
    its ``_SOURCES`` and ``subpackages=`` without importing it."""
    if package not in project_modules() or package_of(package) != package:
        return {}
    sources, rooms = {}, ()
    for node in ast.parse(project_modules()[package].read_text()).body:
        target = (
            node.target if isinstance(node, ast.AnnAssign) else getattr(node, "targets", [0])[0]
        )
        if isinstance(target, ast.Name) and target.id == "_SOURCES":
            sources = ast.literal_eval(node.value)
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call):
            for keyword in node.value.keywords:
                if keyword.arg == "subpackages":
                    rooms = ast.literal_eval(keyword.value)
    names = {name: f"{package}.{module}" for module, group in sources.items() for name in group}
    for room in rooms:
        names.update(published(f"{package}.{room}"))
    return names


def resolve(target: str, name: str | None) -> str | None:
    """The project module an import reaches: ``from scenes import render`` reaches
    `scenes.mitsuba.rendering` through the fronts; None outside the project."""
    modules = project_modules()
    if name is not None and f"{target}.{name}" in modules:
        return f"{target}.{name}"
    if name is not None and name in published(target):
        return resolve(*published(target)[name].rsplit(".", 1))
    if target in modules:
        return target
    parent = target.rpartition(".")[0]
    return resolve(parent, None) if parent else None


def modules_of(package: str) -> list[str]:
    return [m for m in project_modules() if m.split(".")[0] == package]


def where(module: str, line: int) -> str:
    return f"{project_modules()[module].relative_to(ROOT)}:{line}"


PRESENT = [p for p in PACKAGES if (ROOT / p).is_dir()]


@pytest.mark.parametrize("package", PRESENT)
def test_packages_import_only_the_layers_below(package):
    for module in modules_of(package):
        for imp in imports(module):
            top = imp.target.split(".")[0]
            if top in PACKAGES and top != package:
                assert top in ALLOWED[package], f"{where(module, imp.line)} imports {imp.target}"


@pytest.mark.parametrize("package", PRESENT)
def test_only_public_names_cross_packages(package):
    """A module may name a private module or name of its own package only (scenes/photo/
    takes nothing private from scenes/mitsuba/, nor brdf's `_model` from anywhere)."""
    for module in modules_of(package):
        home = package_of(module).split(".")
        for imp in imports(module):
            path, name = imp.target.split("."), imp.name
            if name is not None and f"{imp.target}.{name}" in project_modules():
                path, name = [*path, name], None
            if path[0] not in PACKAGES or path[:-1] == home or path == home:
                continue  # another project's, a module beside this one, or this package's front
            shared = next(
                (i for i, (a, b) in enumerate(zip(path, home, strict=False)) if a != b), len(home)
            )
            private = [p for p in [*path[shared:], name or ""] if p.startswith("_")]
            assert not private, f"{where(module, imp.line)} imports private {imp.target}.{imp.name}"


@pytest.mark.parametrize("package", PRESENT)
def test_no_module_imports_through_its_own_front(package):
    """Inside a package, names come from their modules (``from ..images import tone_map``),
    not from the package's front or a front above it (``from scenes import tone_map``)."""
    for module in modules_of(package):
        home = package_of(module)
        for imp in imports(module):
            front = imp.target == home or home.startswith(f"{imp.target}.")
            if front and imp.target.split(".")[0] == package:
                submodule = imp.name is not None and f"{imp.target}.{imp.name}" in project_modules()
                assert submodule, f"{where(module, imp.line)} imports {imp.name} from {imp.target}"


@pytest.mark.parametrize("package", [m for m in project_modules() if package_of(m) == m])
def test_no_published_name_shadows_a_module(package):
    """A function named like a module of its package would be replaced by that module as
    soon as the module is imported (`scenes.mitsuba.rendering` publishes `render`)."""
    submodules = {
        m.rpartition(".")[2] for m in project_modules() if m.rpartition(".")[0] == package
    }
    assert not submodules & set(published(package))


def import_graph() -> dict[str, dict[str, int]]:
    """Module -> {module it imports: first line}, fronts resolved to the defining modules; a
    package's front imports the modules it publishes from."""
    graph: dict[str, dict[str, int]] = {m: {} for m in project_modules()}
    for module in project_modules():
        for imp in imports(module):
            reached = resolve(imp.target, imp.name)
            if reached is not None and reached != module:
                graph[module].setdefault(reached, imp.line)
        if package_of(module) == module:
            for source in set(published(module).values()):
                graph[module].setdefault(source, 0)
    return graph


def strongly_connected(graph: dict[str, dict[str, int]]) -> list[frozenset[str]]:
    """The import cycles: Tarjan's strongly connected components of more than one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for nxt in graph[node]:
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while not component or component[-1] != node:
                component.append(stack.pop())
            if len(component) > 1:
                found.append(frozenset(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def cycle_text(graph: dict[str, dict[str, int]], component: frozenset[str]) -> str:
    """One cycle through `component`, as ``a (file:line) -> b (...) -> a``."""
    start = min(component)
    path, seen = [start], {start}
    while True:
        node = path[-1]
        nxt = min((n for n in graph[node] if n in component), key=lambda n: (n in seen, n))
        path.append(nxt)
        if nxt in seen:
            break
        seen.add(nxt)
    path = path[path.index(path[-1]) :]
    steps = [f"{a} ({where(a, graph[a][b])})" for a, b in itertools.pairwise(path)]
    return " -> ".join([*steps, path[-1]])


def test_no_import_cycle():
    graph = import_graph()
    cycles = strongly_connected(graph)
    assert not cycles, "import cycles:\n" + "\n".join(cycle_text(graph, c) for c in cycles)
