"""ipmj's layers: every import, at module level or inside a function, goes down.

The floors, bottom to top, are ``ipmj.layers.FLOORS`` (docs/design.md draws them). A module
may import its own package, and any package on a lower floor; packages on one floor are
independent of each other. The test reads the imports with ``ast``: nothing is executed.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import ipmj
from ipmj.layers import FLOORS, floor_of, unit_of

ROOT = Path(ipmj.__file__).parent


def modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def imports(name: str, path: Path) -> list[tuple[int, str]]:
    """(line, module) of every ipmj import in the file, relative imports resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            known = modules_cache()
            for a in node.names:
                full = f"{base}.{a.name}"
                found.append((node.lineno, full if full in known else base))
    return [(line, m) for line, m in found if m == "ipmj" or m.startswith("ipmj.")]


_CACHE: dict[str, Path] = {}


def modules_cache() -> dict[str, Path]:
    if not _CACHE:
        _CACHE.update(modules())
    return _CACHE


def violations() -> list[str]:
    out = []
    for name, path in sorted(modules_cache().items()):
        here, f = unit_of(name), floor_of(name)
        for line, target in imports(name, path):
            there = unit_of(target)
            if there == here:
                continue
            if floor_of(target) >= f:
                out.append(f"{path.relative_to(ROOT.parent)}:{line}: {here} (floor {f}) imports {target} "
                           f"(floor {floor_of(target)})")
    return out


def test_every_import_goes_down_a_floor():
    assert violations() == []


def test_every_package_and_root_module_has_a_floor_and_states_its_job():
    units = {unit_of(n) for n in modules_cache()}
    placed = {u for floor in FLOORS for u in floor}
    assert units - {"ipmj"} == placed, (sorted(units - placed), sorted(placed - units))
    for unit in units:
        path = ROOT.parent / unit.replace(".", "/")
        path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
        doc = ast.get_docstring(ast.parse(path.read_text()))
        assert doc and len(doc.split()) >= 8, unit
        if unit != "ipmj" and path.name == "__init__.py":
            assert "import" in doc, f"{unit}'s docstring does not say what it may import"


def test_at_most_four_modules_at_the_root():
    assert len(list(ROOT.glob("*.py"))) <= 4


def test_the_check_sees_an_upward_import(tmp_path):
    # A lower floor importing a higher one is found (the check can fail).
    assert floor_of("ipmj.plant.mjcf") < floor_of("ipmj.loop.simulation")
    path = tmp_path / "probe.py"
    path.write_text("def f():\n    from ipmj.loop.simulation import simulate\n")
    found = imports("ipmj.plant.probe", path)
    assert found == [(2, "ipmj.loop.simulation.simulate")] or found == [(2, "ipmj.loop.simulation")]
    assert floor_of(found[0][1]) > floor_of("ipmj.plant.probe")


@pytest.mark.parametrize("name", ["ipmj.plant.mjcf", "ipmj.loop.native.engine", "ipmj.files"])
def test_units_are_packages_below_the_root_or_root_modules(name):
    assert unit_of(name) in {u for floor in FLOORS for u in floor}


def test_the_folders_the_compiled_cache_hashes_exist():
    # The native cache's key hashes these packages' sources: a folder moved away would leave
    # a stale compiled step in use (a glob of a missing folder finds nothing, silently).
    from ipmj.loop.native import compiling

    assert all(folder.is_dir() and any(folder.glob("*.py")) for folder in compiling._SOURCES)
