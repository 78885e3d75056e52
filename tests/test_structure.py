"""The package's structure (issue 9): plain imports only, no private names across modules, the
CLI as a package, one pattern for the table scripts."""

from __future__ import annotations

import ast
import collections
import subprocess
import sys
from pathlib import Path

import pytest

from ipmj.experiments.tables import TABLES

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "ipmj"
SCRIPTS = ROOT / "experiments"

#: Every ``experiments/table_NN.py`` is this text with its table's roman id and number.
SCRIPT_TEMPLATE = '''"""Table {id} of the paper, reproduced: paper beside ours (see `ipmj.experiments.tables`).

Usage: python experiments/table_{number:02d}.py [--quick] [--out DIR] [--seeds K] [--jobs N]
"""

import sys

from ipmj.cli.reproduce import table_main

TABLE = "{id}"


def main(argv: list[str] | None = None) -> int:
    """Parse the options, run this table's scenarios, print the paper's values beside ours."""
    return table_main(TABLE, argv)


if __name__ == "__main__":
    sys.exit(main())
'''

DYNAMIC_IMPORTS = {"import_module", "__import__"}


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def import_findings(source: str) -> list[str]:
    """What in ``source`` breaks the import rules: a dynamic import (``import_module``,
    ``__import__``), a private name imported from another module (``from m import _x``,
    ``import m._x``), or a private attribute of an imported module (``m._x``)."""
    tree = ast.parse(source)
    found = []
    imported: set[str] = set()  # names bound to modules or objects imported from elsewhere
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if any(_private(part) for part in a.name.split(".")):
                    found.append(f"line {node.lineno}: import {a.name}")
                imported.add(a.asname or a.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            for a in node.names:
                if _private(a.name) or a.name in DYNAMIC_IMPORTS:
                    found.append(f"line {node.lineno}: from {node.module} import {a.name}")
                imported.add(a.asname or a.name)
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and node.id in DYNAMIC_IMPORTS:
            found.append(f"line {node.lineno}: {node.id}")
        elif isinstance(node, ast.Attribute):
            if node.attr in DYNAMIC_IMPORTS:
                found.append(f"line {node.lineno}: .{node.attr}")
            elif _private(node.attr) and isinstance(node.value, ast.Name) and node.value.id in imported:
                found.append(f"line {node.lineno}: {node.value.id}.{node.attr}")
    return found


def test_the_import_check_finds_each_kind_of_offence():
    assert import_findings("import importlib\nm = importlib.import_module('ipmj.log')\n") == ["line 2: .import_module"]
    assert import_findings("from importlib import import_module\n") == ["line 1: from importlib import import_module"]
    assert import_findings("m = __import__('os')\n") == ["line 1: __import__"]
    assert import_findings("from ipmj.cli import _positive_int\n") == ["line 1: from ipmj.cli import _positive_int"]
    assert import_findings("import mujoco._functions\n") == ["line 1: import mujoco._functions"]
    assert import_findings("from ipmj import log\nlog._frame(1)\n") == ["line 2: log._frame"]
    # Allowed: a module's own private names, a private alias, dunders.
    assert import_findings("import os as _os\n_os.environ\nfrom ipmj import __version__\n"
                           "def _f(): pass\nclass A:\n    def g(self): return self._x\n") == []


#: The one module allowed a dynamic import: ``ipmj.gains.plugins`` imports a user's controller by the
#: ``module.path:NAME`` it is given (issue 22); nothing of ipmj's own is imported that way.
DYNAMIC_IMPORTER = PACKAGE / "gains" / "plugins.py"


def test_no_module_of_ipmj_imports_dynamically_or_a_private_name():
    modules = sorted(PACKAGE.rglob("*.py"))
    assert len(modules) >= 30 and PACKAGE / "cli" / "options.py" in modules
    offences = {str(p.relative_to(ROOT)): f for p in modules if (f := import_findings(p.read_text()))}
    loader = offences.pop(str(DYNAMIC_IMPORTER.relative_to(ROOT)), [])
    assert offences == {}
    assert [f.split(": ", 1)[1] for f in loader] == [".import_module"]  # one call, and nothing private


def test_cli_is_a_package_of_small_modules():
    cli = PACKAGE / "cli"
    assert not (PACKAGE / "cli.py").exists() and not (PACKAGE / "cli_logs.py").exists()
    assert not (PACKAGE / "experiments" / "cli.py").exists()
    names = {p.name for p in cli.glob("*.py")}
    assert {"__init__.py", "__main__.py", "options.py", "command.py", "assess.py", "run.py", "tune.py", "logs.py",
            "reproduce.py"} <= names
    for p in cli.glob("*.py"):
        assert len(p.read_text().splitlines()) < 500, p.name
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'ipmj = "ipmj.cli:main"' in pyproject and '"ipmj.cli"' in pyproject


def test_python_dash_m_ipmj_cli_is_the_command():
    proc = subprocess.run([sys.executable, "-m", "ipmj.cli", "--help"], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for command in ("assess", "run", "tune", "log", "video", "replay", "reproduce"):
        assert command in proc.stdout


def _script_table(path: Path) -> str:
    """The value of the script's ``TABLE = "..."`` assignment."""
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and [t.id for t in node.targets if isinstance(t, ast.Name)] == ["TABLE"]:
            return node.value.value
    raise AssertionError(f"{path.name} has no TABLE assignment")


def test_each_table_has_exactly_one_script():
    scripts = sorted(SCRIPTS.glob("*.py"))
    per_table = collections.Counter(_script_table(p) for p in scripts)
    assert per_table == collections.Counter(list(TABLES))
    assert sorted(p.name for p in scripts) == sorted(f"table_{t.number:02d}.py" for t in TABLES.values())


@pytest.mark.parametrize("tid", list(TABLES))
def test_every_table_script_follows_the_pattern(tid):
    t = TABLES[tid]
    path = SCRIPTS / f"table_{t.number:02d}.py"
    assert path.read_text() == SCRIPT_TEMPLATE.format(id=t.id, number=t.number)


def test_every_package_is_listed_in_pyproject():
    # An editable install finds every folder, a wheel only the listed packages: a package
    # missing from the list works in a checkout and breaks after `pip install .`.
    import tomllib

    root = Path(__file__).resolve().parents[1]
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(root).parts) for p in (root / "ipmj").rglob("__init__.py")}
    assert found <= listed, f"packages missing from pyproject.toml: {sorted(found - listed)}"
    assert "ipmj.models" in listed and (root / "models" / "cartpole.xml").is_file()
