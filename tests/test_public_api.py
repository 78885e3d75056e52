"""The package's face: ``import ipmj`` exposes the public API, the README's first Python
example runs exactly as written, and every document the code or the README cites is in the
repository."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import ipmj

ROOT = Path(__file__).resolve().parents[1]
REQUIRED = ("simulate", "Scenario", "run_scenario", "CartPolePlant", "CartPoleParams", "TABLE_I",
            "build_controller", "read", "write")


def test_public_names_are_exported_and_resolve():
    for name in REQUIRED:
        assert name in ipmj.__all__, name
    for name in ipmj.__all__:
        assert getattr(ipmj, name) is not None, name
        assert name in dir(ipmj)
    # The names are the real objects of their modules, not copies.
    from ipmj import log
    from ipmj.plant import mjcf as plant
    from ipmj.runs import scenario
    from ipmj.loop import simulation as sim

    assert ipmj.simulate is sim.simulate and ipmj.CartPolePlant is plant.CartPolePlant
    assert ipmj.run_scenario is scenario.run_scenario and ipmj.read is log.read and ipmj.write is log.write
    assert ipmj.TABLE_I.M == 1.2 and ipmj.TABLE_I.m == 0.2 and ipmj.TABLE_I.l == 0.36


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        ipmj.simulat  # noqa: B018


def test_import_is_cheap_and_changes_no_environment_variable():
    # `import ipmj` alone must not pull in mujoco (the CLI's parser stays fast), and it leaves
    # the user's environment as it was (MUJOCO_GL included: no backend is chosen on import).
    code = ("import os, sys; os.environ.pop('MUJOCO_GL', None); before = dict(os.environ); import ipmj; "
            "print('mujoco' in sys.modules, 'control' in sys.modules, dict(os.environ) == before)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False", "True"]


def _first_python_block(text: str) -> str:
    blocks = re.findall(r"^```(\w*)\n(.*?)^```", text, flags=re.S | re.M)
    python = [body for lang, body in blocks if lang == "python"]
    assert python, "the README has no ```python block"
    return python[0]


def test_readme_first_python_example_runs_as_written(tmp_path):
    code = _first_python_block((ROOT / "README.md").read_text())
    assert "import ipmj" in code
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert "run completed after 8.0 s" in out.stdout
    # It prints indices, as numbers.
    assert re.search(r"settling time \d+\.\d+ s", out.stdout), out.stdout


#: Files the code writes (not documents that must exist in the repository).
GENERATED = {"REPORT.md", "SUMMARY.md"}


def _cited_documents() -> dict[str, set[str]]:
    sources = [ROOT / "README.md", *sorted((ROOT / "ipmj").rglob("*.py")), *sorted((ROOT / "models").glob("*.xml")),
               *sorted((ROOT / "benchmarks").glob("*.py")), *sorted((ROOT / "experiments").glob("*.py"))]
    cited: dict[str, set[str]] = {}
    for path in sources:
        for doc in re.findall(r"(?<![\w/.-])([\w./-]*\w\.md)\b", path.read_text()):
            if Path(doc).name not in GENERATED:
                cited.setdefault(doc, set()).add(str(path.relative_to(ROOT)))
    return cited


def test_every_cited_document_is_in_the_repository():
    cited = _cited_documents()
    assert "docs/design.md" in cited  # the design document is cited as a path a reader can open
    missing = {doc: where for doc, where in cited.items() if not (ROOT / doc).is_file()}
    assert not missing, f"documents cited but not in the repository: {missing}"
