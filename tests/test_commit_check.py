"""The commit-message convention's checker (scripts/check_commits.py)."""

from __future__ import annotations

import pytest
from check_commits import problems

BODY = "\n\nWhy it changed, the numbers, what stayed the same.\n"


@pytest.mark.parametrize(("message", "wanted"), [
    ("plant: clamp x1 to +-P_d in RK4" + BODY, []),
    ("docs, README: say what a scenario is" + BODY, []),
    ("plant: " + "x" * 66 + BODY, ["subject of 73 characters (at most 72)"]),
    ("Clamp x1 to +-P_d in RK4" + BODY, ["subject not 'area: what changed'"]),
    ("plant: clamp x1\nno blank line", ["no blank line and body after the subject"]),
    ("plant: clamp x1\n", ["no blank line and body after the subject"]),
    ('Revert "plant: clamp x1"' + BODY, []),  # git's subject for a revert
    ('Revert "clamp x1"' + BODY, ["subject not 'area: what changed'"]),
])
def test_each_rule_of_the_convention_is_checked(message: str, wanted: list[str]) -> None:
    assert problems(message) == wanted


def test_the_exceptions_file_lists_hashes_only() -> None:
    from check_commits import exceptions

    assert exceptions("# why\n9ad65fbad  merged without a body\n\n") == ["9ad65fbad"]
    with pytest.raises(ValueError, match="not a commit hash"):
        exceptions("merged without a body\n")
