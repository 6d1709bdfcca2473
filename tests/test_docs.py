"""The docs stand on their own: every repository path README.md and docs/*.md name exists,
and nothing in the repository points at the planning notes that lived outside it.

A path is a token with a slash whose first part is one of the repository's own top-level
folders (plant/, rig/, docs/, config/, ...): MCAP topics such as /plant/truth start with a
slash and are not paths, and run outputs live under runs/, which is no folder of the
repository. A source-looking file (.py, .toml, .md, .ipynb) under any other first part is
refused too, unless that part is one of the few placeholders and output folders below,
so a doc cannot name a file in a folder that does not exist either."""

from __future__ import annotations

import fnmatch
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]

# First parts of paths that docs name on purpose and that are not in the repository: run
# outputs (runs/...), a sweep's output folder and the user's own package, as placeholders.
NOT_IN_REPO = {"runs", "DIR", "mypkg"}
SOURCE_SUFFIXES = (".py", ".toml", ".md", ".ipynb")

# A run of path characters with at least one slash, not preceded by a slash (a topic, an
# absolute path), a word character or a dot (the middle of something longer).
_PATH = re.compile(r"(?<![\w/.~$:-])(\.?[\w][\w.*-]*(?:/[\w.*-]+)+/?)(::\w+)?")

# The planning notes beside the checkout, by name, built so this file does not name them.
NOTES = ("SPEC" + ".md", "DESIGN" + ".md", ".." + "/shared", "/work" + "/shared")

# Pages being rewritten elsewhere that still name the notes; each entry is skipped, with
# its reason, until its rewrite lands. Empty once every page stands alone.
PENDING: dict[str, str] = {}


def _ignored(name: str) -> bool:
    patterns = [p.strip().rstrip("/") for p in (REPO / ".gitignore").read_text().splitlines()
                if p.strip() and not p.startswith("#")]
    return name.startswith(".git") or any(fnmatch.fnmatch(name, p) for p in patterns)


def repository_folders() -> set[str]:
    """The repository's own top-level folders: those git tracks files in (a checkout), or
    failing git, those on disk that are not ignored outputs such as runs/."""
    try:
        tracked = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True,
                                 text=True, timeout=30, check=True).stdout.split()
    except (OSError, subprocess.SubprocessError):
        tracked = []
    folders = {f.split("/")[0] for f in tracked if "/" in f}
    return folders or {p.name for p in REPO.iterdir() if p.is_dir() and not _ignored(p.name)}


def named_paths(text: str, folders: set[str]) -> list[tuple[str, str | None]]:
    """(path, test name or None) for every repository path the text names; a path outside
    the repository's folders is returned only if it looks like a source file."""
    found = []
    for m in _PATH.finditer(text):
        path = m.group(1).rstrip(".")
        first = path.split("/")[0]
        if first in NOT_IN_REPO:
            continue
        if first in folders or path.endswith(SOURCE_SUFFIXES):
            found.append((path, m.group(2)[2:] if m.group(2) else None))
    return found


def missing(path: str, test: str | None) -> str | None:
    """Why the named path is not in the repository, or None if it is."""
    if "*" in path:
        return None if list(REPO.glob(path)) else "matches no file"
    target = REPO / path
    if not target.exists():
        return "does not exist"
    if test is not None and not re.search(rf"^(async )?def {test}\b", target.read_text(), re.M):
        return f"has no test {test}"
    return None


def test_the_extraction_takes_repository_paths_and_leaves_topics_and_outputs():
    folders = {"plant", "docs", "config", "tests", "rig"}
    text = ("See `plant/core.py`, config/modes/mode3.toml and [docs](docs/x.md); plot "
            "/plant/truth.f_n against /servo/tick.f_n; open runs/latest/run.mcap, "
            "DIR/points/ID/summary.json; 10 N/m and 3 rev/s; /dev/shm; "
            "tests/test_x.py::test_y, config/*.toml and rig/. Also bench/x.py.")
    assert named_paths(text, folders) == [
        ("plant/core.py", None), ("config/modes/mode3.toml", None), ("docs/x.md", None),
        ("tests/test_x.py", "test_y"), ("config/*.toml", None), ("rig/", None),
        ("bench/x.py", None)]


def test_a_missing_path_or_test_is_reported():
    assert missing("docs/no-such-page.md", None) == "does not exist"
    assert missing("tests/test_docs.py", "test_that_is_not_here") == \
        "has no test test_that_is_not_here"
    assert missing("config/*.nothing", None) == "matches no file"
    assert missing("tests/test_docs.py", "test_a_missing_path_or_test_is_reported") is None
    assert missing("config/modes/", None) is None


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(REPO)))
def test_every_path_a_doc_names_exists(doc: Path):
    folders = repository_folders()
    assert {"plant", "docs", "config", "rig"} <= folders and "runs" not in folders
    wrong = [f"{path}{'::' + test if test else ''}: {why}"
             for path, test in named_paths(doc.read_text(), folders)
             if (why := missing(path, test)) is not None]
    assert not wrong, f"{doc.relative_to(REPO)} names paths not in the repository: {wrong}"


def _texts() -> list[Path]:
    """Every doc, config and source file of the repository."""
    folders = repository_folders()
    files = [REPO / "README.md", REPO / "pyproject.toml", REPO / ".ci" / "run"]
    for folder in sorted(folders):
        for suffix in ("*.py", "*.md", "*.toml", "*.ipynb"):
            files += [p for p in (REPO / folder).rglob(suffix)
                      if not any(_ignored(part) for part in p.relative_to(REPO).parts)]
    return [p for p in files if p.is_file()]


def test_nothing_points_at_the_planning_notes_outside_the_repository():
    files = _texts()
    assert REPO / "docs" / "model.md" in files and REPO / "rig" / "cli.py" in files
    hits = [f"{p.relative_to(REPO)}:{i}: {line.strip()[:80]}"
            for p in files if str(p.relative_to(REPO)) not in PENDING
            for i, line in enumerate(p.read_text().splitlines(), 1)
            if any(note in line for note in NOTES)]
    assert not hits, "these point outside the repository (say it in docs/ instead):\n" + \
        "\n".join(hits)


if PENDING:
    @pytest.mark.parametrize("page", sorted(PENDING))
    def test_a_pending_page_is_skipped_only_while_it_names_the_notes(page: str):
        if not any(note in (REPO / page).read_text() for note in NOTES):
            pytest.fail(f"{page} no longer names the notes: remove it from PENDING")
        pytest.skip(f"{page}: {PENDING[page]}")
