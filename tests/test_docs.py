"""The documentation's Python blocks run as written, and its pages stay inside the repository.

The Sphinx build itself (``make docs``, warnings as errors) runs in CI after
``make test``; these checks need no Sphinx.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from hybrid_deepc.cli import build_parser
from tests.code_blocks import run_block

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.rst"))
#: Pages whose Python blocks need hardware or a real-time MAVLink link.
NOT_RUN = {"px4.rst"}


def python_blocks(text: str) -> list[str]:
    """The code of every ``.. code-block:: python`` directive of an rst page."""
    blocks, lines = [], text.splitlines()
    for index, line in enumerate(lines):
        if line.strip() != ".. code-block:: python":
            continue
        indent = len(line) - len(line.lstrip()) + 3
        body = []
        for following in lines[index + 1 :]:
            if following.strip() and len(following) - len(following.lstrip()) < indent:
                break
            body.append(following[indent:])
        blocks.append("\n".join(body).strip() + "\n")
    return blocks


BLOCKS = [
    pytest.param(code, id=f"{page.stem}-{number}")
    for page in PAGES
    if page.name not in NOT_RUN
    for number, code in enumerate(python_blocks(page.read_text()))
]


def test_pages_have_runnable_blocks() -> None:
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("code", BLOCKS)
def test_python_block_runs(code: str, tmp_path: Path) -> None:
    result = run_block(code, tmp_path)
    assert result.returncode == 0, result.stderr


def test_every_page_is_in_the_table_of_contents() -> None:
    index = (DOCS / "index.rst").read_text()
    for page in PAGES:
        if page.stem != "index":
            assert re.search(rf"^\s+{page.stem}$", index, re.MULTILINE), page.name


@pytest.mark.parametrize("page", PAGES, ids=lambda page: page.name)
def test_page_links_stay_in_the_repository(page: Path) -> None:
    text = page.read_text()
    assert "://" not in text, f"{page.name} links outside the repository"
    assert "DESIGN" not in text


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The sub-parsers of ``parser`` by name."""
    found: dict[str, argparse.ArgumentParser] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            found.update(action.choices)
    return found


def test_pogox_guide_documents_every_command_and_option() -> None:
    pogox = subcommands(build_parser())["pogox"]
    guide = (DOCS / "pogox.rst").read_text()
    commands = subcommands(pogox)
    assert {"collect", "predict", "plan", "estimate", "run", "compare"} <= set(commands)
    for name, command in commands.items():
        assert f"hybrid-deepc pogox {name}" in guide, name
        for action in command._actions:
            for option in action.option_strings:
                if option.startswith("--") and option != "--help":
                    assert option in guide, f"pogox {name} {option}"
