"""The docs' references resolve: every relative markdown link in README.md and docs/**/*.md names an
existing file (and, with a #fragment, a heading of it), and every result file they quote by its path
exists, so moving a page or a result cannot leave a dangling reference."""

import itertools
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "experiments" / "README.md", ROOT / "pretrained" / "README.md",
         *sorted((ROOT / "docs").rglob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
RESULT_PATH = re.compile(r"`((?:bench|experiments)/results/[^`\s]+)`")


def _prose(text: str) -> str:
    """The page without fenced code blocks and inline code, where brackets are not links."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def _headings_with_code(page: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped (code spans keep their text), spaces to
    '-', a repeated heading numbered."""
    seen: dict[str, int] = {}
    out = set()
    text = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.S | re.M)
    for line in text.splitlines():
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            slug = re.sub(r"[^\w\- ]", "", m.group(1).lower()).replace(" ", "-")
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def _expand(path: str) -> list[str]:
    """`a_{x,y}_b.json` -> a_x_b.json, a_y_b.json."""
    parts = re.split(r"\{([^{}]*)\}", path)
    choices = [[p] if i % 2 == 0 else p.split(",") for i, p in enumerate(parts)]
    return ["".join(c) for c in itertools.product(*choices)]


def test_every_relative_markdown_link_resolves():
    broken = []
    for page in PAGES:
        for target in LINK.findall(_prose(page.read_text())):
            if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
                continue
            file_part, _, fragment = target.partition("#")
            dest = (page.parent / file_part).resolve() if file_part else page
            where = f"{page.relative_to(ROOT)} -> {target}"
            if not dest.exists():
                broken.append(f"{where}: no such file")
            elif fragment and dest.suffix == ".md" and fragment not in _headings_with_code(dest):
                broken.append(f"{where}: no heading with that anchor")
    assert not broken, "broken links:\n" + "\n".join(broken)


def test_every_result_file_a_page_names_exists():
    missing = []
    for page in PAGES:
        for quoted in RESULT_PATH.findall(page.read_text()):
            if any(c in quoted for c in "<*") or "..." in quoted:  # a pattern, not a file
                continue
            for path in _expand(quoted.rstrip(".,;:")):
                if not (ROOT / path).exists():
                    missing.append(f"{page.relative_to(ROOT)}: {path}")
    assert not missing, "result files named but absent:\n" + "\n".join(missing)


def test_the_link_check_fails_on_a_broken_link(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("# Title\n\nSee [there](missing.md) and [here](page.md#title), `[not](a-link.md)`.\n")
    links = LINK.findall(_prose(page.read_text()))
    assert links == ["missing.md", "page.md#title"]
    assert not (tmp_path / "missing.md").exists() and "title" in _headings_with_code(page)
