"""The documentation, code comments and scripts describe the package as it is.

They must not speak of how the package was written (numbered work sessions, "the issue asks",
the writers' compute budget, superseded attempts kept as sections) and must not name paths that
exist on one machine only (``/tmp/...``, ``/work/...``, an absolute interpreter path): commands
are given relative to a clone of the repository.  History belongs in ``CHANGELOG.md``, which is
not scanned.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TREES = ("docs", "benchmarks", "fpe", "langevin_check", "tests")
SUFFIXES = {".py", ".md", ".rst", ".txt", ".toml", ".cfg", ".sh", ".ini"}
# generated during the docs build, not part of the sources
GENERATED = {"_build", "auto_examples", "_generated", "__pycache__"}

# (name, pattern).  Each is specific enough not to hit ordinary words: "session" alone is a pytest
# fixture scope, "issue" alone is ordinary English, "/tmp" without a following name is not a path.
BANNED = (
    ("numbered work session", r"\bsessions? \d+\b"),
    ("work session", r"\b(this|that|earlier|previous|next|later|last|first|since|in a) session\b"),
    ("the issue (a request, not a property)", r"\bthe issue(?:'s)?\b|\bissue's\b|\bissue asks\b|\bissue #?\d+\b"),
    ("the writers' budget", r"\bcompute budget\b|\bthis task(?:'s)?\b"),
    ("superseded attempt", r"\bsuperseded\b|\bfirst attempt\b|\bfirst version of this\b|\bkept for the record\b"
                           r"|\bcorrection of an earlier\b|\bthrowaway\b"),
    ("development diary", r"\bsince these notes\b|\bcommitted earlier\b|\bwhile writing the tests\b"
                          r"|\bto leave the machine\b"),
    ("someone's earlier numbers", r"\bcolleague(?:'s|s)?\b"),
    ("path on one machine", r"(?<![\w.~])/(?:tmp|work|root|home/\w+|Users/\w+)/[\w.-]"),
    ("absolute interpreter path", r"/(?:usr/(?:local/)?bin|opt/\w+/bin)/python|\.pyenv/versions/"),
)
# A phrase may be broken over two lines of a paragraph or of a "#" comment: a space in a pattern
# matches any run of whitespace and comment marks.
PATTERNS = [(name, re.compile(pattern.replace(" ", r"[\s#]+"), re.IGNORECASE)) for name, pattern in BANNED]


def _files() -> list[Path]:
    files = [ROOT / "README.md"]
    for tree in TREES:
        for path in sorted((ROOT / tree).rglob("*")):
            if path.is_file() and path.suffix in SUFFIXES and not GENERATED & set(path.relative_to(ROOT).parts):
                files.append(path)
    return [f for f in files if f.resolve() != Path(__file__).resolve()]


def _hits(text: str) -> list[tuple[int, str, str]]:
    """(line number, pattern name, matched text) of every banned phrase in ``text``."""
    found = []
    for name, pattern in PATTERNS:
        for match in pattern.finditer(text):
            found.append((text.count("\n", 0, match.start()) + 1, name, " ".join(match.group().split())))
    return sorted(found)


def test_the_scan_covers_the_trees() -> None:
    files = _files()
    assert any(f.name == "models.md" for f in files) and any(f.name == "cli.py" for f in files)
    assert len(files) > 50, len(files)


@pytest.mark.parametrize(("text", "name"), [
    ("Session 3, quiet machine: four runs", "numbered work session"),
    ("since session 3 the circles are cut cells", "numbered work session"),
    ("within the issue's 1 %", "the issue (a request, not a property)"),
    ("the issue asks for 1 %", "the issue (a request, not a property)"),
    ("beyond this task's compute budget", "the writers' budget"),
    ("first attempt (staircase, superseded)", "superseded attempt"),
    ("measurements by a colleague", "someone's earlier numbers"),
    ("Kept for the record: the staircase", "superseded attempt"),
    ("Fixed since these notes: closure_law", "development diary"),
    ("the full run was stopped to leave the machine free", "development diary"),
    ("the full 3d run was stopped to leave\n  the machine free", "development diary"),
    ("    # first order, within the\n    # issue's 1 %", "the issue (a request, not a property)"),
    ("fpe figures --quick --out /tmp/figs", "path on one machine"),
    ("see /work/shared/guides/x.md", "path on one machine"),
    ("/root/.pyenv/versions/3.12.1/bin/python -m venv", "absolute interpreter path"),
])
def test_patterns_catch_the_known_phrasings(text: str, name: str) -> None:
    assert name in {hit[1] for hit in _hits(text)}


@pytest.mark.parametrize("text", [
    '@pytest.fixture(scope="session")',
    "the channel width issue is the factor 2 in eq. y2",
    "1 % agreement with the open-plane limit",
    "python benchmarks/bench_engine.py --out results",
    "Path(tempfile.gettempdir()) / 'x'",
    "ratio tmp/total",
    "since the last call (at most every 0.5 s)",
])
def test_patterns_spare_ordinary_text(text: str) -> None:
    assert _hits(text) == []


def test_no_development_diary_or_machine_paths() -> None:
    found = []
    for path in _files():
        text = path.read_text(encoding="utf-8", errors="replace")
        found += [f"{path.relative_to(ROOT)}:{number}: [{name}] {phrase}" for number, name, phrase in _hits(text)]
    assert not found, "text about how the package was written, or a path of one machine:\n" + "\n".join(found)
