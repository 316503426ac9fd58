"""The documents are the project's own: nothing points outside the repository, every relative
link of README.md and docs/*.md resolves, and the README stays a guide (at most 250 lines)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README_MAX_LINES = 250
# spelled in parts, so that this file does not contain what it looks for
OUTSIDE = ("../" + "shared", "shared" + "/spec")
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def _repository_files() -> list[Path]:
    """Tracked files and new ones not ignored (a document written but not yet committed counts)."""
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout
    return [ROOT / p for p in out.decode().split("\0") if p]


def test_no_file_points_outside_the_repository():
    found = []
    for path in _repository_files():
        if not path.is_file():
            continue  # deleted in the work tree, still in the index
        data = path.read_bytes()
        for needle in OUTSIDE:
            if needle.encode() in data:
                line = data[: data.index(needle.encode())].count(b"\n") + 1
                found.append(f"{path.relative_to(ROOT)}:{line}: {needle}")
    assert not found, "references outside the repository:\n" + "\n".join(found)


def test_readme_is_a_guide_of_at_most_250_lines():
    n = len((ROOT / "README.md").read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README.md: {n} lines (at most {README_MAX_LINES}); move detail to docs/ or bench/"


def _documents() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _relative_links(text: str) -> list[str]:
    # code spans and blocks are not links
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    targets = []
    for m in LINK.finditer(text):
        target = m.group(1)
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I) or target.startswith("#"):
            continue  # a URL (http:, mailto:) or an anchor in the same page
        targets.append(target)
    return targets


def test_the_link_pattern_finds_what_a_reader_would_follow():
    text = "see [a](docs/a.md#x), ![p](img.png) and [w](https://example.org), `[c](no.md)`, [s](#top)"
    assert _relative_links(text) == ["docs/a.md#x", "img.png"]


@pytest.mark.parametrize("doc", _documents(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_points_at_an_existing_file(doc: Path):
    missing = []
    for target in _relative_links(doc.read_text(encoding="utf-8")):
        path = (doc.parent / target.split("#", 1)[0]).resolve()
        if not path.exists():
            missing.append(target)
        elif ROOT not in path.parents and path != ROOT:
            missing.append(f"{target} (outside the repository)")
    assert not missing, f"{doc.relative_to(ROOT)}: broken links: {missing}"
