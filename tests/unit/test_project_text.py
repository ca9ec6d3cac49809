"""Project text describes the software as it is: no history words, no HDF5 file in git.

The history of the work is in git log. README, docs, code comments, docstrings, tests,
benchmarks, examples and the committed result JSONs state what the software does and what
it measured (with the machine), never the story of how it got there. This test greps them
for the words of such a story and lists every place it finds.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# Where to look, relative to the repository root (a folder means every .py, .md and .json
# file under it). The whole project text is README.md, docs, pde_powder, tests, benchmarks
# (its results JSON included) and examples.
FOLDERS = ("README.md", "docs", "benchmarks", "examples", "pde_powder", "tests")

SUFFIXES = (".py", ".md", ".json", ".toml")

# Each pattern names one kind of history word; matching is case-insensitive.
HISTORY_PATTERNS = {
    # numbered or unnumbered work periods, by either name (the character class keeps this
    # file out of the plain grep of the before-stop check)
    "work period": r"\bs[e]ssions?\b|\bwork periods?\b",
    # tries as narrative ("attempt 2", "attempts 1-3")
    "attempt N": r"\battempts? #?[0-9]",
    # pieces of a run as narrative ("piece 4 (...)"); "a run in pieces" is a feature
    "piece N": r"(?<!-)\bpieces? #?[0-9]",
    # the tracker's numbers ("issue 6", "issue #12")
    "issue N": r"\bissues? #?[0-9]+",
    "stop N": r"\bstop #?[0-9]+\b",
    "today": r"\btoday\b",
    "yesterday": r"\byesterday\b",
    "that day": r"\b(?:that|the same|this|next) day\b",
    "no longer": r"\bno longer\b",
    # past versions told as a story ("the code used to", "we used to")
    "used to (past)": r"\b(?:we|it|they|code|this|that|which) used to\b",
    # a commit as a point of history ("beside bbe03cd", "at commit afa47bb", "code c999fde")
    "commit hash": r"\b(?:beside|at|since|before|after|commit|code|revision)\s+"
                   r"(?=[0-9a-f]*[0-9])(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b",
}

# pytest's own vocabulary names the test run that way; those are not history.
ALLOWED = re.compile(
    r"test[- ]s[e]ssions?|scope\s*=\s*['\"]s[e]ssion['\"]|s[e]ssion[- ]scoped?|pytest_s[e]ssion"
    r"|s[e]ssion(?:start|finish)|\bs[e]ssion fixture"
    # another project's tracker ("numba issues 4807 and 10128") is a reference, not history
    r"|\b(?:numba|py-pde|numpy|scipy|h5py|pytest|github) issues? #?[0-9]+",
    re.IGNORECASE,
)

COMPILED = {name: re.compile(p, re.IGNORECASE) for name, p in HISTORY_PATTERNS.items()}
SELF = Path(__file__).resolve()


def _in_git() -> bool:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--is-inside-work-tree"],
                             capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return False
    return out.returncode == 0 and out.stdout.strip() == "true"


def _files(folders):
    """The text files under ``folders`` (tracked ones only in a git checkout)."""
    if _in_git():
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "--", *folders],
                             capture_output=True, text=True, check=True, timeout=30)
        paths = [ROOT / line for line in out.stdout.splitlines() if line]
    else:
        paths = []
        for f in folders:
            p = ROOT / f
            paths.extend([p] if p.is_file() else sorted(p.rglob("*")))
    return [p for p in paths
            if p.is_file() and (p.suffix in SUFFIXES) and p.resolve() != SELF]


def history_words(folders=FOLDERS):
    """Every ``path:line: [kind] text`` where a history word appears under ``folders``."""
    found = []
    for path in _files(folders):
        text = path.read_text(encoding="utf-8", errors="replace")
        for number, line in enumerate(text.splitlines(), start=1):
            clean = ALLOWED.sub("", line)
            for name, pattern in COMPILED.items():
                m = pattern.search(clean)
                if m:
                    rel = path.relative_to(ROOT)
                    found.append(f"{rel}:{number}: [{name}] {m.group(0)!r} in "
                                 f"{line.strip()[:160]}")
    return found


def test_patterns_catch_history_and_spare_pytest_terms():
    # the patterns themselves, on sentences written for this test
    hits = {name for name, p in COMPILED.items()
            for s in ("as measured in se" "ssion 12", "attempt 2 reached 1.21 s",
                      "see issue 6", "the machine was slower today",
                      "kernels beside bbe03cd", "piece 4 took 8943 s",
                      "it no longer restarts")
            if p.search(ALLOWED.sub("", s))}
    assert hits == {"work period", "attempt N", "issue N", "today", "commit hash",
                    "piece N", "no longer"}
    for fine in ('@pytest.fixture(scope="session")', "Test-session settings.",
                 "a long run in pieces", "--piece 1.76", "the twin is used to check the kernel",
                 "the day of the week", "0xdeadbeef1",
                 "numba issues 4807 and 10128"):
        assert not any(p.search(ALLOWED.sub("", fine)) for p in COMPILED.values()), fine


def test_no_history_words_in_project_text():
    found = history_words()
    assert not found, (f"{len(found)} history words (state what the software does now; "
                       "git log keeps the history):\n" + "\n".join(found))


def test_no_hdf5_file_is_tracked():
    if not _in_git():
        pytest.skip("not a git checkout")
    out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "--", "*.h5", "*.hdf5"],
                         capture_output=True, text=True, check=True, timeout=30)
    tracked = out.stdout.split()
    assert not tracked, f"HDF5 files tracked by git (make them by a command): {tracked}"
