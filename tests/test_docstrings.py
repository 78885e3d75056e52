"""Docstrings say what and why, with units and shapes, and quote no measured figures.

A figure that a benchmark measures (microseconds a call, runs per second, a speed-up, the size of
a log, how long a tune took) belongs with the command and the machine that measured it: the
``benchmarks/`` scripts print it, and the documentation places it. In a docstring it goes stale
silently. This test reads every module under ``ipmj/`` with ``ast`` (nothing is imported) and
checks the module's docstring and every class and function docstring against ``FIGURE``, a
pattern for measured-performance figures that leaves alone what the model and the protocol
define: a 10 ms derivative filter, a 1 ms tick, 4 or 6 s horizons, 0.5 N of noise, a 20 N limit.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "ipmj"

#: A number (not the end of a word: ``int64 ns`` is none), a range of numbers (``30-60``,
#: ``107 to 208``) or an approximation of one (``~4``).
_NUMBER = r"(?:~\s*)?(?<![\w.])\d[\d,.]*(?:\s*(?:-|–|to)\s*\d[\d,.]*)?"
#: Units of time.
_MICRO = r"(?:us|µs|μs|microseconds?|ns|nanoseconds?)"
_TIME = rf"(?:{_MICRO}|ms|milliseconds?|s|secs?|seconds?|min|minutes?|h|hours?)"
#: Numbers in words, as a speed-up is quoted ("three times faster"), and fractions of a cost.
_NUMBER_WORD = r"\b(?:two|three|four|five|six|seven|eight|nine|ten|twenty|thirty|fifty|a\s+hundred)"
_FRACTION = r"(?:a|one)\s+(?:half|third|quarter|fifth|tenth|hundredth)"
#: What a cost is quoted per.
_UNIT_OF_WORK = r"(?:call|frame|tick|message|step|sample|run|copy|search|evaluation|element)s?"

#: Measured-performance figures. Each alternative needs a number, so that words alone
#: ("once per call", "frames per second", "far faster than real time") do not match.
FIGURE = re.compile(
    "|".join((
        rf"{_NUMBER}\s*{_MICRO}\b",                                            # 4 us, 0.10 us a call
        rf"{_NUMBER}\s*(?:ms|milliseconds?)\s+(?:per|a|an|each)\b",            # 19 ms per call, 3 ms a look-up
        rf"(?:~|\babout\s|\baround\s|\bapprox\w*\s)\s*{_NUMBER}\s*(?:ms|milliseconds?)\b",  # ~0.5 ms, about 15 ms
        rf"{_NUMBER}\s*{_TIME}\s+(?:per|a|an|each)\s+{_UNIT_OF_WORK}\b",         # 5 ms per frame, 2 s a search
        rf"{_NUMBER}\s*(?:runs|steps|ticks|frames|evaluations|calls|messages)\s*(?:/\s*s\b|per\s+(?:second|s)\b)",
        rf"(?:{_NUMBER}|{_NUMBER_WORD})\s*(?:x|×|times)\s+(?:faster|quicker|cheaper|the\s+throughput|the\s+speed"
        r"|as\s+fast)\b",                                                      # 3.3 times the throughput
        r"\btwice\s+(?:as\s+fast|the\s+throughput|the\s+speed)\b",
        rf"\bcosts?\s+(?:about\s+)?{_FRACTION}\b|\b{_FRACTION}\s+of\s+(?:the|its|their)\s+(?:cost|time)\b",  # a quarter
        rf"{_NUMBER}\s*{_TIME}\s+(?:instead\s+of|against|vs\.?|versus)\s+{_NUMBER}\s*{_TIME}\b",  # 144 vs 50 ms
        rf"\bspeed-?ups?\s+(?:of\s+)?{_NUMBER}",                               # a speed-up of 3.3
        rf"{_NUMBER}\s*{_TIME}\s+(?:of\s+)?(?:CPU|wall)\b",                     # 4474 s of CPU, 2424 s wall
        rf"\b(?:CPU|wall)(?:\s+time)?\s+(?:of\s+)?{_NUMBER}\s*{_TIME}\b",         # wall time 40 s
        rf"{_NUMBER}\s*(?:minutes?|hours?)\b",                                 # 40 minutes
        rf"{_NUMBER}\s*(?:[kKMGT]i?B)\b",                                      # 150 MB, 208 kB
        rf"\btook\s+(?:about\s+)?{_NUMBER}\s*{_TIME}\b",                        # took 2424 s
        r"\b(?:a\s+few(?:\s+hundred|\s+thousand)?|about\s+a|half\s+a)\s+"       # a few microseconds a call
        r"(?:microseconds?|nanoseconds?|milliseconds?|seconds?|minutes?|ns|us|µs|ms)\b",
    )),
    re.IGNORECASE,
)

#: (file under ipmj/, phrase) that ``FIGURE`` matches but that is no measurement, with why.
ALLOWED = {
    # A probability written as simulated time: 1 / 5.7e-7 samples of noise at 1 kHz.
    ("indices/settling.py", "about once in 30 minutes of"),
}


def _docstrings(tree: ast.Module):
    """``(name, first line, text)`` of the module's docstring and of every class and function's."""
    for node in ast.walk(tree):
        if not isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        body = node.body
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                and isinstance(body[0].value.value, str):
            yield getattr(node, "name", "<module>"), body[0].value.lineno, body[0].value.value


def _allowed(relative: str, context: str) -> bool:
    """Whether the lines around a match (whitespace collapsed) hold an allowed phrase of the file."""
    return any(relative == f and phrase in context for f, phrase in ALLOWED)


def figures_in(path: Path) -> list[str]:
    """Every docstring line of ``path`` that quotes a measured figure, as ``file:line: [name] text``."""
    relative = path.relative_to(PACKAGE).as_posix()
    found = []
    for name, first, text in _docstrings(ast.parse(path.read_text(encoding="utf-8"))):
        for match in FIGURE.finditer(text):  # over the whole text: a figure may span a line break
            start = text.rfind("\n", 0, match.start()) + 1
            end = text.find("\n", match.end())
            context = " ".join(text[start:None if end < 0 else end].split())
            if not _allowed(relative, context):
                line = first + text.count("\n", 0, match.start())
                found.append(f"ipmj/{relative}:{line}: [{name}] {' '.join(match.group(0).split())!r} in: {context}")
    return found


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_modules_found():
    assert len(MODULES) > 50 and PACKAGE / "loop" / "simulation.py" in MODULES


def test_no_docstring_quotes_a_measured_figure():
    found = [hit for path in MODULES for hit in figures_in(path)]
    assert not found, ("docstrings quoting measured figures (move them to benchmarks/ or the documentation, "
                       "and point there):\n" + "\n".join(found))


def test_allow_list_is_used():
    """Every allowed phrase is still in its file's docstrings (else the entry should go)."""
    for relative, phrase in ALLOWED:
        texts = [text for _, _, text in _docstrings(ast.parse((PACKAGE / relative).read_text(encoding="utf-8")))]
        assert any(phrase in " ".join(t.split()) for t in texts), (relative, phrase)


@pytest.mark.parametrize("text", [
    "about 0.10 us a call",
    "66.9 runs/s",
    "took 2424 s",
    "(~19 ms per call)",
    "compiles it (~0.5 ms)",
    "edits an existing MjModel in place (~4 us)",
    "renders 640x480 in ~5 ms per frame",
    "plant's parameters (about 15 ms, so the run itself does not pay for it)",
    "a few hundred ns per sample: 300 ns",
    "about 3.3 times the throughput of one run at a time",
    "it is 2.4x faster than level 3",
    "about three times faster",
    "a speed-up of 2.9",
    "about 3.3 times\n  the throughput of one run at a time",
    "a batch of 60 runs costs about a quarter of 60 single runs",
    "packed directly, at a tenth of its cost",
    "``read`` then takes 144 ms instead of 50 ms",
    "a few microseconds per call",
    "(saves about a microsecond per physics step)",
    "that import costs about a second in every worker process",
    "(half a second in every worker process)",
    "2424 s (40 minutes) wall and 4474 s of CPU",
    "12000 steps per second",
    "0.03-0.05 s each evaluation",
    "~150 MB each",
    "107 to 208 kB per simulated second",
])
def test_figure_pattern_catches(text):
    assert FIGURE.search(text), text


@pytest.mark.parametrize("text", [
    "a 10 ms derivative filter",
    "horizons of 4 or 6 s",
    "the testbed's 1 ms control tick",
    "input noise of 0.5 N, held for 10 ms",
    "the 20 N actuator limit",
    "equal within 1e-9",
    "the model's 2 % settling time is about 3 s",
    "so a 2 s run at 30 fps has 60 frames",
    "fps: frames per second.",
    "advances exactly once per call",
    "the printed rule adapts about 5 times slower there",
    "with a step of a fifth of the box; the first restart may use at most half of the evaluations",
    "at many times the cost",
    "MuJoCo's 4x multisampling, 640x480 pixels, 7x7 rules, a 3 x 3 expm",
    "the engine runs far faster than real time",
    "it took 6 of 3000 single-bit flips for a truncation",
    "delay in seconds as whole control ticks; control_period: s, default 0.01",
    "(log times (n,) int64 ns, offsets (n,) int64)",
])
def test_figure_pattern_spares(text):
    assert not FIGURE.search(text), FIGURE.search(text)
