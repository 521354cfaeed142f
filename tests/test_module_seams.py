"""The seams between modules are public (issue 16's "public seams instead of
reach-throughs"): no module of ours imports a private (``_name``) name from
another - a helper two modules share is given a public name and, when it is
a whole concern (the command-line option kinds), a module of its own
(`plugin/command_options.py`).  The test reads the sources, so it holds for
modules no other test imports."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("plugin", "delegate", "bake", "graph", "specialize", "usdview_scripts", "tests")
# Test helper modules imported by name from tests/.
TEST_HELPERS = {p.stem for p in (ROOT / "tests").glob("*.py") if not p.stem.startswith("test_")}


def ours(node: ast.ImportFrom) -> bool:
    module = node.module or ""
    return (node.level > 0 or module.startswith("lightspeed") or module in TEST_HELPERS
            or module.startswith("test_"))


def private_imports(root: Path = ROOT, folders=PACKAGES) -> list[str]:
    found = []
    for folder in folders:
        for path in sorted((root / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.ImportFrom) and node.module != "__future__" and ours(node):
                    found += [f"{path.relative_to(root)}:{node.lineno} imports {alias.name}"
                              for alias in node.names
                              if alias.name.startswith("_") and not alias.name.startswith("__")]
    return found


def test_no_module_imports_a_private_name_from_another():
    assert private_imports() == []


def test_the_check_sees_a_private_import(tmp_path):
    """Proof by breaking: a module importing ``_x`` from one of ours is found,
    one importing it from the standard library is not."""
    (tmp_path / "plugin").mkdir()
    (tmp_path / "plugin" / "probe.py").write_text(
        "from lightspeed.cli import _not_public\nfrom os import _exit\n", encoding="utf-8")
    assert private_imports(tmp_path, ("plugin",)) == ["plugin/probe.py:1 imports _not_public"]


def defined_private_names(tree: ast.AST) -> set[str]:
    """The ``_names`` a module defines: functions, classes, assigned
    attributes (``self._x = ...``) and assigned names."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            names.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.arg):
            names.add(node.arg)
    return {n for n in names if n.startswith("_")}


def private_attribute_reads(root: Path = ROOT, folders=PACKAGES[:-1]) -> list[str]:
    """``obj._name`` where no code of the same module defines ``_name``: a
    reach into another module's private state (``session.graph._version``)."""
    found = []
    for folder in folders:
        for path in sorted((root / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            own = defined_private_names(tree)
            for node in ast.walk(tree):
                if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                        and not node.attr.startswith("__") and node.attr not in own):
                    found.append(f"{path.relative_to(root)}:{node.lineno} reads "
                                 f"{ast.unparse(node.value)}.{node.attr}")
    return found


def test_no_module_reads_another_modules_private_attributes():
    assert private_attribute_reads() == []


def test_the_check_sees_a_private_attribute_read(tmp_path):
    (tmp_path / "plugin").mkdir()
    (tmp_path / "plugin" / "probe.py").write_text(
        "class Own:\n    def __init__(self):\n        self._mine = 1\n\n"
        "def f(session, other):\n    return session.graph._version + other._mine\n",
        encoding="utf-8")
    assert private_attribute_reads(tmp_path, ("plugin",)) == [
        "plugin/probe.py:6 reads session.graph._version"]
