"""The package's import graph: no import circle, no private name used across modules.

The graph is read from the source (every ``import`` statement, including those
inside functions, which would otherwise hide a circle); its nodes are modules, and
a package's ``__init__`` importing its own submodules is not an edge back. A private
name is one that starts with an underscore. Using one of another module (``from
jaxpbr.x import _y`` or ``x._y``) is a violation, except from a private module of
the user's own package (``jaxpbr/brdf/_model.py`` may use the private names of
``jaxpbr/brdf/_terms.py``: a package's private modules are its shared toolkit).

The known violations are listed below, each to be removed by moving the shared
code to a module both may use. The test fails on a new one, and also when a listed
one is gone, so that the lists stay current.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "jaxpbr"

KNOWN_CIRCLES: set[frozenset[str]] = set()

# A module is a room to be known: at most MAX_LINES lines. The modules above it,
# with the length each may not exceed until it is split.
MAX_LINES = 1500
KNOWN_LONG: dict[str, int] = {}

KNOWN_PRIVATE_USES: set[tuple[str, str]] = set()


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _package(module: str) -> str:
    return module.rsplit(".", 1)[0]


def _may_use_private(user: str, target: str) -> bool:
    """Whether ``user`` may use the private names of module ``target``."""
    if user == target:
        return True
    private_module = target.rsplit(".", 1)[-1].startswith("_")
    return private_module and _package(target) in (user, _package(user))


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute name of what ``node``, in ``module`` (file ``path``), imports."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    if path.name != "__init__.py":
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


@functools.cache
def _edges() -> tuple[dict[str, set[str]], set[tuple[str, str]]]:
    """Module -> modules it imports, and the (user, "module.name") private uses."""
    modules = _modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    private: set[tuple[str, str]] = set()
    for module, path in modules.items():
        tree = ast.parse(path.read_text())
        aliases: dict[str, str] = {}  # local name -> jaxpbr module it names
        for node in ast.walk(tree):
            targets: list[tuple[str, str | None, str]] = []
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("jaxpbr"):
                        targets.append((a.name, None, a.asname or a.name))
            elif isinstance(node, ast.ImportFrom):
                source = _resolve(module, path, node)
                if not source.startswith("jaxpbr"):
                    continue
                for a in node.names:
                    if f"{source}.{a.name}" in modules:
                        targets.append((f"{source}.{a.name}", None, a.asname or a.name))
                    else:
                        targets.append((source, a.name, a.asname or a.name))
            for target, name, local in targets:
                if target in modules and _package(module) != target:
                    # (A package importing its own submodules is not an edge.)
                    if not (module == _package(target) and path.name == "__init__.py"):
                        graph[module].add(target)
                if (
                    name is not None
                    and name.startswith("_")
                    and not _may_use_private(module, target)
                ):
                    private.add((module, f"{target}.{name}"))
                if name is None:
                    aliases[local] = target
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                target = aliases[node.value.id]
                if not _may_use_private(module, target):
                    private.add((module, f"{target}.{node.attr}"))
    return graph, private


def _circles(graph: dict[str, set[str]]) -> set[frozenset[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: set[frozenset[str]] = set()

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.add(frozenset(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_graph_is_read() -> None:
    # Guards the reader: a broken resolver would find no edges and pass.
    graph, _ = _edges()
    assert "jaxpbr.brdf._dfg" in graph["jaxpbr.ibl"]
    assert "jaxpbr.ibl._prefilter" in graph["jaxpbr.ibl._split_sum"]
    assert "jaxpbr.brdf" in graph["jaxpbr.sampling._material"]
    assert "jaxpbr.brdf._terms" in graph["jaxpbr.brdf._model"]
    assert _may_use_private("jaxpbr.brdf._model", "jaxpbr.brdf._terms")
    assert not _may_use_private("jaxpbr.raster.rasterizer", "jaxpbr.raster.clip")
    assert not _may_use_private("jaxpbr.ibl", "jaxpbr.brdf._dfg")


def test_no_new_import_circle() -> None:
    circles = _circles(_edges()[0])
    new = circles - KNOWN_CIRCLES
    gone = KNOWN_CIRCLES - circles
    assert not new, f"import circles: {[sorted(c) for c in new]}"
    assert not gone, f"circles gone, remove them from KNOWN_CIRCLES: {gone}"


def test_no_new_private_use_across_modules() -> None:
    private = _edges()[1]
    new = sorted(private - KNOWN_PRIVATE_USES)
    gone = sorted(KNOWN_PRIVATE_USES - private)
    assert not new, "private names used across modules:\n" + "\n".join(
        f"{user} uses {name}" for user, name in new
    )
    assert not gone, f"gone, remove them from KNOWN_PRIVATE_USES: {gone}"


def test_brdf_imports_no_integrator() -> None:
    # The BRDF is the lowest shading layer: the tables' integrators (ibl) and the
    # samplers build on it, never the other way round.
    graph, _ = _edges()
    brdf = {m for m in graph if m == "jaxpbr.brdf" or m.startswith("jaxpbr.brdf.")}
    imported = set().union(*(graph[m] for m in brdf))
    above = {"jaxpbr.ibl", "jaxpbr.sampling", "jaxpbr.ltc"}
    assert not {m for m in imported if m in above or _package(m) in above}


def _reachable(graph: dict[str, set[str]], start: set[str]) -> set[str]:
    seen: set[str] = set()
    todo = sorted(start)
    while todo:
        m = todo.pop()
        for w in graph.get(m, ()):
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


# What the rasteriser's primitives may build on: the maths toolkit, colour (texture
# decoding) and files (colour's tables).
RASTER_MAY_IMPORT = {"jaxpbr._math", "jaxpbr.color", "jaxpbr.io"}


def test_raster_imports_no_shading_or_assets() -> None:
    # raster/ is the primitives (cameras, clipping, rasterisation, interpolation,
    # textures, antialiasing); shading, lights, assets and the renderer build on
    # it (render/), never the other way round, directly or through another module.
    graph, _ = _edges()
    raster = {
        m for m in graph if m == "jaxpbr.raster" or m.startswith("jaxpbr.raster.")
    }
    outside = _reachable(graph, raster) - raster - RASTER_MAY_IMPORT
    assert not outside, f"jaxpbr.raster reaches {sorted(outside)}"
    # The reader sees the renderer's edges (the test above is not vacuous).
    assert "jaxpbr.raster.rasterizer" in _reachable(graph, {"jaxpbr.render.deferred"})


def test_circles_are_found() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert _circles(graph) == {frozenset({"a", "b", "c"})}
    assert _circles({"a": {"b"}, "b": set()}) == set()


def test_modules_stay_short() -> None:
    lengths = {
        p.relative_to(PACKAGE.parent).as_posix(): len(p.read_text().splitlines())
        for p in PACKAGE.rglob("*.py")
    }
    too_long = {
        path: n for path, n in lengths.items() if n > KNOWN_LONG.get(path, MAX_LINES)
    }
    assert not too_long, f"modules longer than allowed (lines): {too_long}"
    shorter = {p: lengths[p] for p in KNOWN_LONG if lengths.get(p, 0) <= MAX_LINES}
    assert not shorter, f"now short enough, remove them from KNOWN_LONG: {shorter}"
