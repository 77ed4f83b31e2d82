"""Check the commit messages after the recorded base (.ci/commit-base) against the README's
convention: a subject of at most 72 characters, 'area: what changed', then a blank line and a
body. Merge commits are not checked. Exit 1 naming each commit that breaks it.

    python scripts/check_commits.py [--base REV]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASE_FILE = ROOT / ".ci" / "commit-base"
EXCEPTIONS_FILE = ROOT / ".ci" / "commit-exceptions"
"""Commits merged before the check could stop them, one per line: the hash, then why."""
SUBJECT_MAX = 72
SUBJECT = re.compile(r"[A-Za-z0-9_./-]+(, [A-Za-z0-9_./-]+)*: \S.*")
REVERT = re.compile(r'Revert "(.*)"')  # git's own subject for a revert of a commit


def problems(message: str) -> list[str]:
    """What in one commit message breaks the convention (empty: nothing).

    Args:
        message: the whole message, subject first, as ``git log --format=%B`` gives it.

    Returns:
        One short phrase per problem.
    """
    lines = message.rstrip("\n").split("\n")
    subject = lines[0]
    found = []
    if len(subject) > SUBJECT_MAX:
        found.append(f"subject of {len(subject)} characters (at most {SUBJECT_MAX})")
    reverted = REVERT.fullmatch(subject)
    if not SUBJECT.fullmatch(reverted.group(1) if reverted else subject):
        found.append("subject not 'area: what changed'")
    if len(lines) < 3 or lines[1] != "" or not any(line.strip() for line in lines[2:]):
        found.append("no blank line and body after the subject")
    return found


def exceptions(text: str) -> list[str]:
    """The commit hashes of an exceptions file (the first word of each line that is not a
    comment; at least 7 hex digits each, or ValueError)."""
    found = []
    for line in text.splitlines():
        word = line.split("#", 1)[0].split()
        if word:
            if not re.fullmatch(r"[0-9a-f]{7,40}", word[0]):
                raise ValueError(f"{EXCEPTIONS_FILE.name}: {word[0]!r} is not a commit hash")
            found.append(word[0])
    return found


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", default=None, help="check the commits after REV "
                        "(default: the one in .ci/commit-base)")
    args = parser.parse_args(argv)
    base = args.base or BASE_FILE.read_text().strip()
    try:
        _git("rev-parse", "--verify", "--quiet", f"{base}^{{commit}}")
    except subprocess.CalledProcessError:
        print(f"check_commits: base {base} is not in this clone (shallow?): nothing checked")
        return 0
    hashes = _git("rev-list", "--no-merges", f"{base}..HEAD").split()
    excepted = exceptions(EXCEPTIONS_FILE.read_text() if EXCEPTIONS_FILE.exists() else "")
    bad = 0
    for commit in hashes:
        if any(commit.startswith(e) for e in excepted):
            continue
        found = problems(_git("log", "-1", "--format=%B", commit))
        if found:
            bad += 1
            subject = _git("log", "-1", "--format=%s", commit).strip()
            print(f"check_commits: {commit[:9]} {subject!r}: {'; '.join(found)}")
    print(f"check_commits: {len(hashes)} commits after {base[:9]}, {bad} break the convention "
          "(README, Contributing)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
