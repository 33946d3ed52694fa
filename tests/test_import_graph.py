"""The import graph of admemo's top-level parts, and two rules on it.

A node is a top-level part ``admemo.X`` of the package: a sub-package (``admemo.training``) or a top-level
module (``admemo.checks``); ``admemo`` is the package's own ``__init__``. An edge ``admemo.X -> admemo.Y``
means some module under X imports something under Y. Edges are read from the source (AST, nothing is
imported) and they count:

- every ``import`` / ``from ... import`` statement anywhere in a module: at module level, inside ``if`` /
  ``try`` blocks (``if TYPE_CHECKING:`` included), and inside functions and methods (lazy imports);
  relative imports are resolved against the module's package;
- string references ``"admemo.pkg.mod:Attr"`` (the lazy tables of the CLI's commands and of the model
  backends, loaded by ``importlib``).

Not counted: ``importlib.import_module`` of a computed name (none import admemo modules).

The rules: no cycle between nodes (a strongly connected component of more than one node, e.g.
``admemo.eval <-> admemo.training``), and no import of ``admemo.cli`` outside ``src/admemo/cli/``. Inside the
packages of :data:`NO_INNER_CYCLES` the same holds one level down: the graph of their modules (a module imports
another of the package, ``from admemo.reproduce import allway`` included) has no cycle either.

``python -m tests.test_import_graph`` prints the graph (each node, the nodes it imports and how many import
sites) and any cycle with the import sites of its edges.
"""

from __future__ import annotations

import ast
import re
import sys
from collections import defaultdict
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = SRC / "admemo"
ROOT = "admemo"
_REF = re.compile(r"^(admemo(?:\.[A-Za-z_][A-Za-z0-9_]*)+):[A-Za-z_][A-Za-z0-9_.]*$")

# Edges left out of the cycle check, each with the reason it is still there: ("admemo.x", "admemo.y"): "why".
# Empty: admemo's parts form no cycle. A cycle is broken by moving the shared code into the lower part, not by
# listing it here.
ALLOWED_EDGES: dict[tuple[str, str], str] = {}


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _node(module: str) -> str:
    """The top-level part ``admemo.X`` of a dotted module name under admemo (``admemo`` for the root)."""
    parts = module.split(".")
    return ROOT if len(parts) == 1 else ".".join(parts[:2])


def _is_part(name: str) -> bool:
    return (PKG / f"{name}.py").exists() or (PKG / name / "__init__.py").exists()


def _targets(tree: ast.AST, module: str, is_pkg: bool):
    """(line, imported module) for each import site of admemo modules in ``tree``."""
    package = module if is_pkg else module.rpartition(".")[0]
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            for a in n.names:
                if a.name == ROOT or a.name.startswith(ROOT + "."):
                    yield n.lineno, a.name
        elif isinstance(n, ast.ImportFrom):
            if n.level:
                base = package.split(".")
                base = base[:len(base) - (n.level - 1)]
                mod = ".".join(base + ([n.module] if n.module else []))
            else:
                mod = n.module or ""
            if mod == ROOT:  # ``from admemo import checks``: the names are the parts
                for a in n.names:
                    yield n.lineno, f"{ROOT}.{a.name}" if _is_part(a.name) else ROOT
            elif mod.startswith(ROOT + "."):
                yield n.lineno, mod
        elif isinstance(n, ast.Constant) and isinstance(n.value, str) and (m := _REF.match(n.value)):
            yield n.lineno, m.group(1)


def import_sites() -> list[tuple[str, str, str]]:
    """(importing node, imported node, "path:line") for every import site between two different nodes."""
    sites = []
    for path in sorted(PKG.rglob("*.py")):
        module = _module_name(path)
        tree = ast.parse(path.read_text(), str(path))
        for line, target in _targets(tree, module, path.name == "__init__.py"):
            a, b = _node(module), _node(target)
            if a != b:
                sites.append((a, b, f"{path.relative_to(SRC.parent)}:{line}"))
    return sites


def graph(sites=None) -> dict[str, dict[str, list[str]]]:
    """node -> imported node -> its import sites."""
    g: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for a, b, where in sites if sites is not None else import_sites():
        g[a][b].append(where)
        g[b]  # every node appears, importing nothing if need be
    return {a: dict(bs) for a, bs in g.items()}


def cycles(g: dict[str, dict[str, list[str]]], allowed=ALLOWED_EDGES) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted; allowed edges left out."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g.get(v, {}):
            if (v, w) in allowed:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(g):
        if v not in index:
            visit(v)
    return sorted(out)


def describe_cycle(g, comp: list[str]) -> str:
    lines = [" <-> ".join(comp)]
    for a in comp:
        for b in comp:
            if b in g.get(a, {}) and (a, b) not in ALLOWED_EDGES:
                lines.append(f"  {a} -> {b}: " + ", ".join(g[a][b]))
    return "\n".join(lines)


NO_INNER_CYCLES = ("admemo.reproduce",)
"""Packages whose modules must not import each other in a cycle."""


def module_graph(package: str) -> dict[str, dict[str, list[str]]]:
    """module -> imported module -> import sites, for the modules of ``package`` importing each other (a
    ``from package import name`` whose name is a module of it is an edge to that module)."""
    root = PKG.joinpath(*package.split(".")[1:])
    g: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for path in sorted(root.rglob("*.py")):
        module = _module_name(path)
        g[module]
        tree = ast.parse(path.read_text(), str(path))
        for line, target in _targets(tree, module, path.name == "__init__.py"):
            targets = [target]
            if target == package:  # ``from admemo.reproduce import allway``: the names that are its modules
                node = next(n for n in ast.walk(tree) if getattr(n, "lineno", None) == line
                            and isinstance(n, ast.ImportFrom))
                subs = [f"{package}.{a.name}" for a in node.names if (root / f"{a.name}.py").exists()
                        or (root / a.name / "__init__.py").exists()]
                targets = subs or targets
            for t in targets:
                if (t == package or t.startswith(package + ".")) and t != module:
                    g[module][t].append(f"{path.relative_to(SRC.parent)}:{line}")
    return {a: dict(bs) for a, bs in g.items()}


def cli_imports_outside_cli(sites=None) -> list[str]:
    return sorted(f"{where} imports admemo.cli" for a, b, where in (sites if sites is not None else import_sites())
                  if b == f"{ROOT}.cli" and a != f"{ROOT}.cli")


def test_no_cycle_between_top_level_parts():
    g = graph()
    assert len(g) > 10, "the graph found almost no admemo imports: is SRC right?"
    found = cycles(g)
    assert not found, "cycles between admemo's parts:\n" + "\n".join(describe_cycle(g, c) for c in found)


def test_no_cycle_between_the_modules_of_a_package():
    for package in NO_INNER_CYCLES:
        g = module_graph(package)
        assert len(g) > 5, f"{package}: found almost no modules"
        found = cycles(g, allowed={})
        assert not found, f"cycles between the modules of {package}:\n" + "\n".join(
            " <-> ".join(c) + "".join(f"\n  {a} -> {b}: {', '.join(g[a][b])}" for a in c for b in c if b in g[a])
            for c in found)


def test_the_reproduction_sits_above_eval():
    """``admemo.reproduce`` orchestrates ``eval`` (and training, data, ...); nothing under those imports it back."""
    g = graph()
    assert "admemo.eval" in g.get("admemo.reproduce", {})
    assert [a for a, bs in g.items() if "admemo.reproduce" in bs and a != "admemo.cli"] == []


def test_the_module_graph_sees_package_imports(tmp_path, monkeypatch):
    pkg = tmp_path / "admemo" / "p"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("from admemo.p.a import x\n")
    (pkg / "a.py").write_text("from admemo.p import b\nx = 1\n")
    (pkg / "b.py").write_text("def f():\n    from admemo.p.a import x\n")
    monkeypatch.setattr(sys.modules[__name__], "SRC", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "PKG", tmp_path / "admemo")
    g = module_graph("admemo.p")
    assert set(g["admemo.p.a"]) == {"admemo.p.b"} and set(g["admemo.p.b"]) == {"admemo.p.a"}
    assert cycles(g, allowed={}) == [["admemo.p.a", "admemo.p.b"]]


def test_no_import_of_the_cli_outside_the_cli():
    assert cli_imports_outside_cli() == []


def test_allowed_edges_still_exist():
    """An allow-listed edge that no import makes any more is removed from the list."""
    g = graph()
    assert [e for e in ALLOWED_EDGES if e[1] not in g.get(e[0], {})] == []


def test_the_reader_sees_every_kind_of_import(tmp_path):
    src = ("from __future__ import annotations\nimport admemo.sim.world\nfrom admemo import checks\n"
           "from ..eval import memory\nfrom . import core\n"
           "def f():\n    from admemo.cli.main import main\n"
           "TABLE = {'tiny': 'admemo.models.tiny.modeling_tiny:TinyVLA'}\n")
    got = sorted(t for _, t in _targets(ast.parse(src), "admemo.training.rl.trainer", False))
    assert got == ["admemo.checks", "admemo.cli.main", "admemo.models.tiny.modeling_tiny", "admemo.sim.world",
                   "admemo.training.eval", "admemo.training.rl"]
    got = sorted(t for _, t in _targets(ast.parse("from ...eval import memory\n"), "admemo.training.rl.trainer", False))
    assert got == ["admemo.eval"]
    g = graph([("admemo.a", "admemo.b", "x:1"), ("admemo.b", "admemo.c", "y:2"), ("admemo.c", "admemo.a", "z:3"),
               ("admemo.c", "admemo.d", "w:4")])
    assert cycles(g) == [["admemo.a", "admemo.b", "admemo.c"]]
    assert cycles(g, allowed={("admemo.c", "admemo.a"): "test"}) == []


def main() -> int:
    sites = import_sites()
    g = graph(sites)
    for a in sorted(g):
        deps = ", ".join(f"{b.removeprefix(ROOT + '.')} ({len(w)})" for b, w in sorted(g[a].items()))
        print(f"{a} -> {deps or '-'}")
    found = cycles(g)
    print()
    print("cycles:" if found else "cycles: none")
    for c in found:
        print(describe_cycle(g, c))
    for package in NO_INNER_CYCLES:
        inner = cycles(module_graph(package), allowed={})
        print(f"cycles between the modules of {package}: " + ("none" if not inner else "; ".join(map(" <-> ".join, inner))))
        found = found or inner
    bad = cli_imports_outside_cli(sites)
    print("imports of admemo.cli outside cli/: " + ("none" if not bad else ""))
    for b in bad:
        print("  " + b)
    if ALLOWED_EDGES:
        print("allowed edges (left out of the cycle check):")
        for (a, b), why in ALLOWED_EDGES.items():
            print(f"  {a} -> {b}: {why}")
    return 1 if found or bad else 0


if __name__ == "__main__":
    sys.exit(main())
