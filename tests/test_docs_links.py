"""Every relative link and image in README.md and the docs/ pages resolves: the file exists
(relative to the page's own folder, as GitHub and other Markdown viewers read it), and a
``#anchor`` names a heading of the page it points to. Fast: text only, no FMUs.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from h2plant.resources import checkout_root

ROOT = checkout_root()
needs_checkout = pytest.mark.skipif(ROOT is None, reason="README and docs/ live in the checkout")

#: ``[text](target)`` and ``![alt](target)``, with an optional "title"; the text may hold
#: backticks, not brackets.
_LINK = re.compile(r"!?\[[^\]\n]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_FENCE = re.compile(r"^\s*(```|~~~)")
_CODE_SPAN = re.compile(r"(`+).+?\1")
_EXTERNAL = ("http://", "https://", "mailto:", "ftp://")


def _pages(root: Path) -> list[Path]:
    return [root / "README.md", *sorted((root / "docs").rglob("*.md"))]


def _prose(text: str, blank_code: bool = True) -> list[tuple[int, str]]:
    """The lines of ``text`` outside fenced code blocks, with inline code spans blanked (unless
    ``blank_code`` is false)."""
    lines, fenced = [], False
    for n, line in enumerate(text.splitlines(), 1):
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            lines.append((n, _CODE_SPAN.sub("", line) if blank_code else line))
    return lines


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]|<[^>]+>", "", heading).strip().lower()
    text = re.sub(r"\]\([^)]*\)", "", text).replace("[", "")  # [text](link) -> text
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(text: str) -> set[str]:
    """The anchors of every ``#`` heading of a Markdown page (duplicates get -1, -2, ...)."""
    seen: dict[str, int] = {}
    out = set()
    for _, line in _prose(text, blank_code=False):  # code in a heading is part of its anchor
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            slug = _slug(m.group(1))
            k = seen.get(slug, 0)
            seen[slug] = k + 1
            out.add(slug if k == 0 else f"{slug}-{k}")
    return out


def broken_links(page: Path, root: Path) -> list[str]:
    """Each relative link or image of ``page`` that does not resolve, as 'page:line: target
    (reason)'."""
    bad = []
    for n, line in _prose(page.read_text()):
        for target in _LINK.findall(line):
            if target.startswith(_EXTERNAL):
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page.resolve()
            where = f"{page.relative_to(root)}:{n}: {target}"
            if not dest.is_relative_to(root.resolve()):
                bad.append(f"{where} (outside the repository)")
            elif not dest.exists():
                bad.append(f"{where} (no such file {dest.relative_to(root.resolve())})")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest.read_text()):
                bad.append(f"{where} (no heading with the anchor #{anchor})")
    return bad


@needs_checkout
def test_every_relative_link_and_image_in_readme_and_docs_resolves():
    pages = _pages(ROOT)
    assert len(pages) >= 8, pages  # README and the guide's pages
    bad = [b for page in pages for b in broken_links(page, ROOT)]
    assert not bad, "links that do not resolve:\n" + "\n".join(bad)


@needs_checkout
def test_readme_links_every_docs_page():
    """The guide is reachable from README: each docs/*.md page is linked from it."""
    readme = (ROOT / "README.md").read_text()
    missing = [p.name for p in sorted((ROOT / "docs").glob("*.md"))
               if f"](docs/{p.name})" not in readme]
    assert not missing, f"README.md does not link {missing}"


def test_the_check_finds_what_is_broken(tmp_path):
    """The checker itself: a missing file, a missing image, a bad anchor, a link out of the
    repository are found; code, external links and good anchors are not flagged."""
    (tmp_path / "docs" / "figures").mkdir(parents=True)
    (tmp_path / "docs" / "figures" / "a.png").write_bytes(b"png")
    (tmp_path / "docs" / "guide.md").write_text(
        "# The guide, `h2plant guide`\n\n## Exit status\n\n![a](figures/a.png) [up](../README.md)"
        " [here](#exit-status) [top](#the-guide-h2plant-guide)\n")
    (tmp_path / "README.md").write_text(
        "# x\n\n[ok](docs/guide.md#exit-status) [web](https://example.org/x.md)\n"
        "`[code](nowhere.md)`\n```\n[fenced](nowhere.md)\n```\n"
        "[gone](docs/gone.md) ![img](docs/figures/b.png) [anchor](docs/guide.md#no-such)\n"
        "[out](../../etc/passwd)\n")
    bad = broken_links(tmp_path / "README.md", tmp_path)
    assert [b.split(": ", 1)[1].split(" ")[0] for b in bad] == [
        "docs/gone.md", "docs/figures/b.png", "docs/guide.md#no-such", "../../etc/passwd"]
    assert broken_links(tmp_path / "docs" / "guide.md", tmp_path) == []


def _block(text: str, first: str) -> list[str]:
    """The lines of the first fenced block, or table, of ``text`` whose first line starts with
    ``first``."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith(first):
            end = i
            while end < len(lines) and lines[end].strip() and not _FENCE.match(lines[end]):
                end += 1
            return lines[i:end]
    raise AssertionError(f"no block starting with {first!r}")


@needs_checkout
@pytest.mark.parametrize("page, first", [
    ("commands.md", "h2plant build-fmu "),  # the command synopsis
    ("fmu.md", "| FMU (`build/fmu/`)"),      # the table of the four FMUs
    ("fmu.md", "from fmpy import simulate_fmu"),
])
def test_what_readme_shows_of_a_page_is_that_page_s_text(page, first):
    """README keeps a few blocks of the guide's pages as a taste; they must not drift apart."""
    readme = (ROOT / "README.md").read_text()
    text = (ROOT / "docs" / page).read_text()
    assert _block(readme, first) == _block(text, first)
