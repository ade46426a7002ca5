"""Documentation references resolve inside the repository.

Every relative markdown link (and its ``#anchor``) and every file path quoted as code in
``README.md`` and ``docs/*.md`` must name a file of the repository, and nothing in the product
(``sdm_logic``, ``SDMExtension``, ``README.md``, ``docs``) may cite notes that live outside it.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
CODE = re.compile(r"`([^`\n]+)`")
# a quoted repository path: at least one folder, a file name with one of these suffixes
PATH = re.compile(r"[\w.*-]+(?:/[\w.*-]+)+\.(?:py|md|png|ui|txt|toml|json)\b")
FENCE = re.compile(r"^\s*```")
# a repository path named in source code (docstrings, comments, defaults)
SOURCE_PATH = re.compile(
    r"(?<![\w/.])(?:docs|benchmarks|tests|sdm_logic|SDMExtension)(?:/[\w.*-]+)+"
    r"\.(?:py|md|png|ui|txt|toml|json)\b"
)
OUTSIDE = re.compile(r"ARCHITECTURE\.md|shared/notes|\.\./shared/|contracts\.md")
PRODUCT_SUFFIXES = {".py", ".md", ".txt", ".ui", ".json", ".cmake", ""}


def _prose(text: str) -> list[str]:
    """Lines outside fenced code blocks."""
    lines, fenced = [], False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
        elif not fenced:
            lines.append(line)
    return lines


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as hyphens."""
    text = heading.strip().lower().replace("`", "")
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(text: str) -> set[str]:
    """Anchors of the headings of a markdown text (repeated headings get ``-1``, ``-2``)."""
    seen: dict[str, int] = {}
    out = set()
    for line in _prose(text):
        match = re.match(r"#{1,6}\s+(.*)", line)
        if match:
            slug = _slug(match.group(1))
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def _link_problem(target: str, page: Path, root: Path) -> str | None:
    if re.match(r"[a-z]+:", target):  # https:, mailto:
        return None
    path, _, anchor = target.partition("#")
    file = (page.parent / path).resolve() if path else page
    if not file.exists() or root not in (file, *file.parents):
        return f"link {target!r}: no file {file}"
    if anchor and file.suffix == ".md" and anchor not in anchors(file.read_text("utf-8")):
        return f"link {target!r}: no heading with anchor #{anchor} in {file.name}"
    return None


def _path_problem(path: str, root: Path) -> str | None:
    found = list(root.glob(path)) if "*" in path else [root / path]
    if not any(p.exists() for p in found):
        return f"code reference {path!r}: no such file in the repository"
    return None


def broken_references(page: Path, root: Path = ROOT) -> list[str]:
    """Links and quoted paths of one markdown page that do not resolve, one line each."""
    text = "\n".join(_prose(page.read_text("utf-8")))  # a link's text may span lines
    problems = [p for t in LINK.findall(text) if (p := _link_problem(t, page, root))]
    for span in CODE.findall(text):
        problems += [p for t in PATH.findall(span) if (p := _path_problem(t, root))]
    return problems


def source_path_problems(files: list[Path], root: Path = ROOT) -> list[str]:
    """Repository paths named in source files that do not exist, ``file: path`` each."""
    return [
        f"{file}: {problem}"
        for file in files
        for path in SOURCE_PATH.findall(file.read_text("utf-8"))
        if (problem := _path_problem(path, root))
    ]


def outside_citations(files: list[Path]) -> list[str]:
    """``file:line`` of every citation of notes outside the repository."""
    hits = []
    for file in files:
        for n, line in enumerate(file.read_text("utf-8", errors="replace").splitlines(), 1):
            if OUTSIDE.search(line):
                hits.append(f"{file}:{n}: {line.strip()}")
    return hits


def _product_files() -> list[Path]:
    files = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    for folder in ("sdm_logic", "SDMExtension"):
        files += [
            p for p in sorted((ROOT / folder).rglob("*"))
            if p.is_file() and p.suffix in PRODUCT_SUFFIXES and "__pycache__" not in p.parts
        ]
    return files


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_reference_resolves(page):
    assert broken_references(page) == []


def test_pages_exist_for_every_package():
    names = {p.name for p in PAGES}
    for page in ("architecture.md", "contributing.md", "solver.md", "tagging.md", "model.md",
                 "phantom.md", "validation.md", "slicer.md", "batch.md"):
        assert page in names


def test_paths_named_in_the_code_exist():
    files = [
        p for folder in ("sdm_logic", "SDMExtension", "benchmarks", "tests")
        for p in sorted((ROOT / folder).rglob("*.py")) if p.name != "test_docs.py"
    ]
    assert source_path_problems(files) == []


def test_nothing_cites_notes_outside_the_repository():
    assert outside_citations(_product_files()) == []


def test_the_checks_catch_broken_references(tmp_path):
    """The checker itself: broken links, anchors, paths and citations are reported."""
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "real.md").write_text("# A `real` heading: yes\n", "utf-8")
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "mod.py").write_text("", "utf-8")
    page = tmp_path / "README.md"
    page.write_text(
        "[ok](docs/real.md) [ok](docs/real.md#a-real-heading-yes) [web](https://x.org/a.md)\n"
        "`pkg/mod.py` `pkg/*.py` `pkg/<name>.py` and `sdm run --out out/x.vtu`\n"
        "[gone](docs/missing.md) [bad anchor](docs/real.md#nope) ![img](docs/x.png)\n"
        "`pkg/other.py`, `pkg/*.md` ![an image whose text\nspans two lines](docs/y.png)\n"
        "```\n[in a code block](not/checked.md) `not/checked.py`\n```\n",
        "utf-8",
    )
    problems = broken_references(page, tmp_path)
    assert len(problems) == 6, problems
    for word in ("missing.md", "#nope", "x.png", "pkg/other.py", "pkg/*.md", "y.png"):
        assert sum(word in p for p in problems) == 1, (word, problems)
    src = tmp_path / "pkg" / "src.py"
    src.write_text('"""See ``docs/real.md``, ``docs/gone.md``; writes out/docs/x.md."""\n', "utf-8")
    assert [p.split("'")[1] for p in source_path_problems([src], tmp_path)] == ["docs/gone.md"]
    cite = tmp_path / "pkg" / "cites.py"
    cite.write_text('"""See ARCHITECTURE.md."""\n# fine\n# ../shared/notes/x\n', "utf-8")
    assert [h.split(":")[-2] for h in outside_citations([cite])] == ["1", "3"]
