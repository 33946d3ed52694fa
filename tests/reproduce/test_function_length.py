"""No function of ``admemo.reproduce`` is longer than :data:`MAX_LINES` lines (a stage or a report section each)."""

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[2] / "src" / "admemo" / "reproduce"
MAX_LINES = 60


def long_functions(root: Path = PKG, limit: int = MAX_LINES) -> list[str]:
    """``path:line name (n lines)`` of every function or method (nested ones too) over ``limit`` lines, counted from
    its ``def`` line to its last line."""
    found = []
    for path in sorted(root.rglob("*.py")):
        for n in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > limit:
                found.append(f"{path.relative_to(root.parent)}:{n.lineno} {n.name} ({n.end_lineno - n.lineno + 1} lines)")
    return found


def test_no_function_of_the_package_is_over_60_lines():
    assert len(list(PKG.rglob("*.py"))) >= 8, "found almost no modules: is PKG right?"
    assert long_functions() == []


def test_the_check_sees_long_and_nested_functions(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(60))
    (tmp_path / "m.py").write_text(f"def short():\n    pass\n\n\ndef long():\n{body}\n\n\nclass C:\n    def m(self):\n"
                                   "        def inner():\n" + "\n".join(f"            y{i} = {i}" for i in range(60)) + "\n")
    got = long_functions(tmp_path)
    assert [g.split()[1] for g in got] == ["long", "m", "inner"]
