"""No import cycles in roadcalc_ros, and the core groups depend one way (issue 15).

The import graph is read from the sources with ``ast`` (every ``import`` / ``from ... import``
of a roadcalc_ros module, at module level and inside functions alike, relative imports
resolved); Tarjan's algorithm finds its strongly connected components, and a cycle is a
component of more than one module (or a module importing itself). An import of
``pkg.mod`` is an edge to the module ``pkg.mod`` (``from pkg import name`` to ``pkg.name`` when
that is a module, else to ``pkg``).
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PKG = "roadcalc_ros"

#: the core's groups, each allowed to import only the groups listed (and itself)
CORE_LAYERS = {
    "numerics": {"kernels"},  # solve_dae's loop compiled for a compiled rhs (issue 12)
    "metrics": {"kernels"},   # the compiled rainflow counting (issue 12, kernels.cycles)
    "kernels": set(),     # compiled twins of hot loops (issue 12): called from above, import nothing
    "models": {"numerics", "kernels"},
    "virtual": {"models", "numerics", "kernels"},
    "method": {"models", "numerics", "kernels"},
    "study": {"method", "models", "numerics", "metrics"},
}


def modules(root: Path = REPO / PKG) -> dict[str, Path]:
    """Dotted module name -> file, for every .py file of the package."""
    out = {}
    for p in sorted(root.rglob("*.py")):
        rel = p.relative_to(root.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        out[".".join(parts)] = p
    return out


def import_graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the package's modules it imports anywhere in its source."""
    graph = {m: set() for m in mods}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        here = name.split(".") if is_pkg else name.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = here[:len(here) - node.level + 1]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in mods else mod
                           for a in node.names]
            for t in targets:
                # the longest prefix that is a module of the package
                parts = t.split(".")
                while parts and ".".join(parts) not in mods:
                    parts.pop()
                if parts and parts[0] == PKG:
                    graph[name].add(".".join(parts))
    return graph


def tarjan(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components (Tarjan 1972), iterative."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                out.append(sorted(comp))
    return out


def cycles(graph) -> list[list[str]]:
    return [c for c in tarjan(graph) if len(c) > 1 or c[0] in graph[c[0]]]


def test_tarjan_finds_a_planted_cycle():
    """The detector itself: a 3-cycle with a tail and a self-import are found, a DAG is clean."""
    g = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e"}}
    assert sorted(cycles(g)) == [["a", "b", "c"], ["e"]]
    assert cycles({"a": {"b", "c"}, "b": {"c"}, "c": set()}) == []


def test_graph_sees_function_level_and_relative_imports(tmp_path):
    pkg = tmp_path / PKG
    (pkg / "sub").mkdir(parents=True)
    for f in ("__init__.py", "sub/__init__.py"):
        (pkg / f).write_text("")
    (pkg / "sub" / "a.py").write_text("def f():\n    from roadcalc_ros.sub import b\n")
    (pkg / "sub" / "b.py").write_text("from .a import f\n")
    g = import_graph(modules(pkg))
    assert g[f"{PKG}.sub.a"] == {f"{PKG}.sub.b"} and g[f"{PKG}.sub.b"] == {f"{PKG}.sub.a"}
    assert cycles(g) == [[f"{PKG}.sub.a", f"{PKG}.sub.b"]]


def test_no_import_cycles():
    g = import_graph(modules())
    assert len(g) > 40 and f"{PKG}.cli.invert" in g
    found = cycles(g)
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_core_groups_depend_one_way():
    g = import_graph(modules())
    core = f"{PKG}.core."
    bad = []
    for mod, deps in g.items():
        if not mod.startswith(core):
            continue
        group = mod[len(core):].split(".")[0]
        for d in deps:
            if not d.startswith(core):
                if d.startswith(PKG + ".") and d != f"{PKG}.core":
                    bad.append(f"{mod} -> {d} (the core imports only the core)")
                continue
            other = d[len(core):].split(".")[0]
            if other != group and other not in CORE_LAYERS.get(group, set()):
                bad.append(f"{mod} -> {d}")
    assert set(CORE_LAYERS) >= {m[len(core):].split(".")[0] for m in g if m.startswith(core)}
    assert not bad, "core groups imported against the layering:\n" + "\n".join(bad)


if __name__ == "__main__":
    for c in cycles(import_graph(modules())):
        print(" <-> ".join(c))
    sys.exit(0)
