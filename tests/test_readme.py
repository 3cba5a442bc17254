"""README.md stays short, its code fences balance and its Python blocks run as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.code_blocks import run_block

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
FENCE = re.compile(r"^```(\w*)\s*$")


def code_blocks(text: str) -> list[tuple[str, str]]:
    """``(language, code)`` of every fenced block; fails on an unclosed fence."""
    blocks, language, lines = [], None, []
    for number, line in enumerate(text.splitlines(), 1):
        match = FENCE.match(line)
        if language is None:
            if match:
                language, lines = match.group(1), []
            elif line.lstrip().startswith("```"):
                raise AssertionError(f"line {number}: indented or odd code fence {line!r}")
        elif line.strip() == "```":
            blocks.append((language, "\n".join(lines) + "\n"))
            language = None
        else:
            lines.append(line)
    assert language is None, "a code fence is never closed"
    return blocks


def test_readme_is_at_most_200_lines() -> None:
    assert len(README.splitlines()) <= 200


def test_fences_balance_and_every_block_names_its_language() -> None:
    blocks = code_blocks(README)
    assert blocks
    assert all(language for language, _ in blocks)


def test_readme_keeps_the_two_command_quick_start() -> None:
    bash = "".join(code for language, code in code_blocks(README) if language == "bash")
    assert "make run" in bash and "make test" in bash


def test_local_links_point_at_files() -> None:
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        assert "://" not in target, f"link outside the repository: {target}"
        assert (ROOT / target).exists(), target
    assert "DESIGN" not in README


PYTHON_BLOCKS = [code for language, code in code_blocks(README) if language == "python"]


@pytest.mark.parametrize(
    "code", PYTHON_BLOCKS, ids=[f"block{i}" for i in range(len(PYTHON_BLOCKS))]
)
def test_python_block_runs(code: str, tmp_path: Path) -> None:
    result = run_block(code, tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip(), "every README example prints its result"
