"""The documentation (issue 26): the site builds with ``mkdocs build --strict`` (a broken link,
a missing page or an API name that no longer exists fails it), its navigation holds the pages
a reader looks for, the API reference lists every public name with its docstring, and every
Python block of README.md and docs/ runs as written (counted; a block that is not meant to run
says so in its fence, with the reason: ```` ```python title="not run: WHY" ````). A block
followed by "which prints" and a ``text`` block must print exactly that text."""

from __future__ import annotations

import contextlib
import html
import importlib
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import ipmj

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: A fenced block: its info string and its body.
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", flags=re.S | re.M)
#: The fence of a Python block that is not meant to run, and its reason.
NOT_RUN = re.compile(r'title="not run: ([^"]+)"')
#: The pages of the site's navigation the issue lists, by file.
REQUIRED_PAGES = ["getting-started.md", "physics.md", "controllers.md", "reproduction.md", "own-controller.md",
                  "learning.md", "sweeps.md", "logs.md", "reliability.md", "performance.md", "design.md", "api.md"]


def documents() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]


def python_blocks(text: str) -> list[dict]:
    """The Python blocks of a Markdown text, in order: ``{"code", "reason", "prints"}``; the
    reason is None for a block meant to run, ``prints`` the text block a "which prints" after
    it shows (or None)."""
    fences = list(FENCE.finditer(text))
    blocks = []
    for i, m in enumerate(fences):
        info = m.group(1).strip()
        if not (info == "python" or info.startswith("python ")):
            continue
        reason = NOT_RUN.search(info)
        prints = None
        if i + 1 < len(fences):
            between = text[m.end():fences[i + 1].start()]
            if between.strip() == "which prints" and fences[i + 1].group(1).strip() == "text":
                prints = fences[i + 1].group(2)
        blocks.append({"code": m.group(2), "reason": reason.group(1) if reason else None, "prints": prints})
    return blocks


def test_the_block_finder_reads_fences_reasons_and_outputs():
    text = ('```python\nprint(1)\n```\n\nwhich prints\n\n```text\n1\n```\n\n```sh\nls\n```\n\n'
            '```python title="not run: needs a Ray cluster"\nimport ray\n```\n')
    blocks = python_blocks(text)
    assert [b["reason"] for b in blocks] == [None, "needs a Ray cluster"]
    assert blocks[0]["prints"] == "1\n" and blocks[1]["prints"] is None


@pytest.mark.parametrize("path", documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_python_block_runs_as_written(path, tmp_path, monkeypatch):
    blocks = python_blocks(path.read_text())
    for b in blocks:
        assert b["reason"] is None or b["reason"].strip(), "a block not run must say why"
    monkeypatch.chdir(tmp_path)  # whatever a block writes lands here
    monkeypatch.syspath_prepend(str(ROOT))  # the examples import from the repository's root
    namespace: dict = {"__name__": "__docs__"}
    ran = 0
    for k, b in enumerate(blocks):
        if b["reason"] is not None:
            continue
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(b["code"], f"{path.name}, Python block {k + 1}", "exec"), namespace)
        ran += 1
        if b["prints"] is not None:
            assert out.getvalue() == b["prints"], (path.name, k + 1)
    print(f"{path.relative_to(ROOT)}: {ran} Python blocks ran, {len(blocks) - ran} marked not to run")


def test_the_documents_hold_python_blocks_and_none_is_skipped_silently():
    counts = {p.relative_to(ROOT).as_posix(): python_blocks(p.read_text()) for p in documents()}
    total = sum(len(b) for b in counts.values())
    not_run = [(p, b["reason"]) for p, bs in counts.items() for b in bs if b["reason"] is not None]
    # The README's first example, the learning loop and the plug-in at least; each block not
    # run is listed with its reason.
    assert total >= 3 and len(counts["README.md"]) >= 1, counts
    assert all(reason for _, reason in not_run)
    # A fence spelled otherwise (```py, ```Python, ```python3) would escape the count.
    for p in documents():
        odd = [m.group(1) for m in FENCE.finditer(p.read_text())
               if m.group(1).strip().lower() in ("py", "python3", "pycon") or m.group(1).startswith("Python")]
        assert not odd, (p, odd)


def test_the_navigation_holds_the_issue_s_pages():
    text = (ROOT / "mkdocs.yml").read_text()
    nav = text[text.index("\nnav:"):]
    missing = [page for page in REQUIRED_PAGES if f": {page}" not in nav and f"- {page}" not in nav]
    assert not missing, missing
    for page in REQUIRED_PAGES:
        assert (DOCS / page).is_file(), page


def test_the_api_reference_names_every_public_name_where_it_is_defined():
    text = (DOCS / "api.md").read_text()
    targets = re.findall(r"^::: ([\w.]+)$", text, flags=re.M)
    by_name = {t.rsplit(".", 1)[1]: t for t in targets}
    for name in ipmj.__all__:
        if name == "__version__":
            assert "__version__" in text
            continue
        assert name in by_name, f"ipmj.{name} is not in docs/api.md"
        module, attr = by_name[name].rsplit(".", 1)
        assert getattr(importlib.import_module(module), attr) is getattr(ipmj, name), by_name[name]


def _text(page: str) -> str:
    return html.unescape(re.sub(r"<[^>]+>", "", page))


def _words(doc: str, n: int = 4) -> str:
    """The first ``n`` words of a docstring's prose as the site shows it: section headers
    (``Attributes:``) dropped, and the name of a first ``name: description`` entry."""
    lines = [x for x in doc.strip().splitlines() if not re.fullmatch(r"\s*[A-Z]\w*:\s*", x)]
    first = " ".join(" ".join(lines).split())
    first = re.sub(r"^\w+: ", "", first)
    return " ".join(re.sub(r"[`*]", "", first).split()[:n])


def test_the_site_builds_strictly_and_its_api_page_shows_every_docstring(tmp_path):
    site = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert done.returncode == 0, done.stderr[-4000:]
    api = (site / "api" / "index.html").read_text()
    words = " ".join(_text(api).split())
    text = (DOCS / "api.md").read_text()
    for target in re.findall(r"^::: ([\w.]+)$", text, flags=re.M):
        assert f'id="{target}"' in api, target
        module, _, attr = target.rpartition(".")
        obj = getattr(importlib.import_module(module), attr)
        doc = obj.__doc__ if not isinstance(obj, ipmj.CartPoleParams) else None  # TABLE_I: an instance
        if doc:
            assert _words(doc) in words, (target, _words(doc))
    for page in REQUIRED_PAGES:
        assert (site / page.removesuffix(".md") / "index.html").is_file() or page == "index.md", page


def test_the_readme_is_short_and_its_pictures_and_links_exist():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(images) >= 3 and all((ROOT / i).is_file() for i in images), images
    links = [link.split("#")[0] for link in re.findall(r"(?<!!)\[[^\]]*\]\(([^)]+)\)", text)
             if not link.startswith(("http://", "https://"))]
    missing = [link for link in links if not (ROOT / link).exists()]
    assert links and not missing, missing
    # The README's test command is the one CI runs, verbatim, and the one the site gives.
    (command,) = [b for info, b in (m.groups() for m in FENCE.finditer(text)) if "pytest" in b]
    assert command.strip() in (ROOT / ".ci" / "run").read_text()
    site = (ROOT / "docs" / "getting-started.md").read_text()
    assert [b for info, b in (m.groups() for m in FENCE.finditer(site)) if "pytest" in b] == [command]
