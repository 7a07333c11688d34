"""The docs' pages (docs/, built by Sphinx in .ci/run): every page is reachable from the index
through toctrees, and every ``python`` block of a Markdown page runs as a newcomer runs it,
saved as a script, in a fresh interpreter, from an unrelated folder."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
SKIP = {"_build", "_ext", "_static", "_templates"}
SUFFIXES = (".md", ".rst")


def pages() -> list[Path]:
    """Every source page of the site (docs/README.md, if any, is not a page: conf.py
    excludes it)."""
    found = [
        p
        for p in DOCS.rglob("*")
        if p.suffix in SUFFIXES and not SKIP & set(p.relative_to(DOCS).parts)
    ]
    return sorted(p for p in found if p.relative_to(DOCS) != Path("README.md"))


# ```{toctree} / :::{toctree} blocks of MyST, ``.. toctree::`` of reStructuredText
MD_TOCTREE = re.compile(r"^(```+|:::+)\{toctree\}[^\n]*\n(.*?)^\1[ \t]*$", re.M | re.S)
RST_TOCTREE = re.compile(r"^\.\. toctree::[^\n]*\n((?:[ \t]+[^\n]*\n|[ \t]*\n)*)", re.M)


def toctree_entries(page: Path) -> list[Path]:
    text = page.read_text()
    blocks = [m.group(2) for m in MD_TOCTREE.finditer(text)] if page.suffix == ".md" else []
    if page.suffix == ".rst":
        blocks = [m.group(1) for m in RST_TOCTREE.finditer(text)]
    entries = []
    for block in blocks:
        for line in block.splitlines():
            line = line.strip()
            if not line or line.startswith(":"):  # options (:maxdepth:, :caption:, ...)
                continue
            explicit = re.fullmatch(r".*<(.+)>", line)  # "Title <path>"
            name = explicit.group(1) if explicit else line
            if re.match(r"[a-z]+://", name) or name == "self":
                continue
            base = DOCS if name.startswith("/") else page.parent
            entries.append((base / name.lstrip("/")).resolve())
    return entries


def source_of(entry: Path) -> Path | None:
    for suffix in SUFFIXES:
        if entry.with_name(entry.name + suffix).exists():
            return entry.with_name(entry.name + suffix)
    return None


def reachable(root: Path) -> tuple[set[Path], list[str]]:
    seen, todo, dangling = {root}, [root], []
    while todo:
        page = todo.pop()
        for entry in toctree_entries(page):
            source = source_of(entry)
            if source is None:
                dangling.append(f"{page.relative_to(DOCS)} lists {entry}")
            elif source not in seen:
                seen.add(source)
                todo.append(source)
    return seen, dangling


def test_every_page_is_in_a_toctree_reachable_from_the_index():
    index = DOCS / "index.md"
    seen, dangling = reachable(index)
    assert not dangling, dangling
    orphans = [str(p.relative_to(DOCS)) for p in pages() if p not in seen]
    assert not orphans, f"pages in no toctree (add them to docs/index.md): {orphans}"


def test_the_toctree_reader_finds_entries_of_both_syntaxes(tmp_path):
    # the check above is only as good as this reader: an entry it missed would report a
    # listed page as orphaned, one it invented would hide an orphan
    (tmp_path / "a.md").write_text("# A\n\n```{toctree}\n:maxdepth: 1\n\nb\nSee <sub/c>\n```\n")
    (tmp_path / "b.rst").write_text("B\n=\n\n.. toctree::\n   :hidden:\n\n   /d\n\nText.\n")
    entries = toctree_entries(tmp_path / "a.md") + toctree_entries(tmp_path / "b.rst")
    expected = [tmp_path / "b", tmp_path / "sub" / "c", DOCS / "d"]
    assert entries == [p.resolve() for p in expected]


PYTHON_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.M | re.S)
BLOCKS = [
    pytest.param(source, id=f"{page.relative_to(DOCS)}:{n}")
    for page in pages()
    if page.suffix == ".md"
    for n, source in enumerate(PYTHON_BLOCK.findall(page.read_text()), start=1)
]


def test_the_pages_have_python_examples():
    assert BLOCKS, "no ```python block found in docs/*.md: the reader of blocks is broken"


@pytest.mark.slow
@pytest.mark.parametrize("source", BLOCKS)
def test_python_block_runs_as_a_script(source, tmp_path):
    script = tmp_path / "snippet.py"
    script.write_text(source)
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
