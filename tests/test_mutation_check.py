"""The mutation check (tools/mutation_check.py) cannot rot unseen: every mutant's original text
is still in its file, once, so each mutant still says something about today's code."""

import importlib.util
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_every_mutant_still_applies_to_exactly_one_place():
    spec = importlib.util.spec_from_file_location("mutation_check", ROOT / "tools" / "mutation_check.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    counts = {(m.file, m.description): (ROOT / m.file).read_text().count(m.original) for m in module.MUTANTS}
    assert len(counts) == len(module.MUTANTS) > 0
    assert {k: n for k, n in counts.items() if n != 1} == {}
    assert all(m.file in module.TESTS for m in module.MUTANTS)
