"""Sweep grids: axes, spec files and the cells they expand to."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hybrid_deepc.errors import SweepError
from hybrid_deepc.sweep.grid import SweepSpec, build_spec, load_spec, parse_grid, parse_value

pytestmark = pytest.mark.core

names = st.from_regex(r"[a-z][a-z0-9-]{0,6}", fullmatch=True).filter(
    lambda n: n not in {"cell", "repeat", "status", "error", "host", "command"}
)
values = st.lists(
    st.from_regex(r"[a-z0-9.]{1,5}", fullmatch=True), min_size=1, max_size=3, unique=True
)


@given(
    axes=st.dictionaries(names, values, min_size=0, max_size=3),
    repeats=st.integers(1, 3),
)
def test_cells_are_every_combination_times_the_repeats(
    axes: dict[str, list[str]], repeats: int
) -> None:
    spec = SweepSpec(
        ("lti-demo", "--noise", "0.1"), {k: tuple(v) for k, v in axes.items()}, repeats
    )
    cells = spec.cells()
    assert len(cells) == math.prod(len(v) for v in axes.values()) * repeats
    assert len({cell.key for cell in cells}) == len(cells)
    expected = [
        dict(zip(axes, combination, strict=True))
        for combination in itertools.product(*axes.values())
        for _ in range(repeats)
    ]
    for cell, chosen in zip(cells, expected, strict=True):
        assert cell.command[:3] == ("lti-demo", "--noise", "0.1")
        options = cell.command[3:]
        assert dict(zip(options[::2], options[1::2], strict=True)) == {
            f"--{name}": value for name, value in chosen.items()
        }
        assert cell.axes == {name: parse_value(value) for name, value in chosen.items()}


def test_a_cell_key_depends_on_its_words_and_repeat_only() -> None:
    one = SweepSpec(("lti-demo",), {"seed": ("0", "1")}).cells()
    again = SweepSpec(("lti-demo",), {"seed": ("0", "1", "2")}).cells()
    assert [c.key for c in one] == [c.key for c in again[:2]]
    repeated = SweepSpec(("lti-demo",), {"seed": ("0",)}, repeats=2).cells()
    assert repeated[0].key == one[0].key and repeated[1].key != one[0].key


def test_axis_values_read_as_numbers_where_they_are() -> None:
    assert parse_value("3") == 3 and isinstance(parse_value("3"), int)
    assert parse_value("1.30") == 1.3
    assert parse_value("dapc") == "dapc"
    assert parse_value("sd-mpc") == "sd-mpc"


def test_grid_items_parse_and_bad_ones_are_named() -> None:
    assert parse_grid(["controller=dapc,sd-mpc", "--seed=0,1"]) == {
        "controller": ("dapc", "sd-mpc"),
        "seed": ("0", "1"),
    }
    with pytest.raises(SweepError, match="'seed'"):
        parse_grid(["seed"])
    with pytest.raises(SweepError, match="twice"):
        parse_grid(["seed=0", "seed=1"])
    with pytest.raises(SweepError, match="repeats a value"):
        SweepSpec(("x",), {"seed": ("0", "0")})
    with pytest.raises(SweepError, match="column"):
        SweepSpec(("x",), {"status": ("0",)})
    with pytest.raises(SweepError, match="needs a command"):
        build_spec(None, ["seed=0"], [])


def test_spec_file_and_command_line_combine(tmp_path: Path) -> None:
    path = tmp_path / "study.toml"
    path.write_text(
        'command = "pogox run --cycles 3 --noise"\nrepeats = 2\n'
        '[axes]\ncontroller = ["dapc", "sd-mpc"]\nseed = [0, 1]\napex = [1.3]\n'
    )
    spec = load_spec(path)
    assert spec.command == ("pogox", "run", "--cycles", "3", "--noise")
    assert spec.axes == {"controller": ("dapc", "sd-mpc"), "seed": ("0", "1"), "apex": ("1.3",)}
    assert len(spec.cells()) == 2 * 2 * 1 * 2
    combined = build_spec(path, ["seed=5"], ["pogox", "run", "--cycles", "1"])
    assert combined.axes["seed"] == ("5",) and combined.command[-1] == "1"
    assert combined.repeats == 2


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("command = 3\n", "'command' must be"),
        ('command = "x"\nextra = 1\n', "unknown keys"),
        ('command = "x"\n[axes]\nseed = []\n', "non-empty list"),
        ('command = "x"\nrepeats = "2"\n', "repeats must be an integer"),
        ("command = [", "not TOML"),
    ],
)
def test_bad_spec_files_are_named(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SweepError, match=message):
        load_spec(path)
    with pytest.raises(SweepError, match=r"missing\.toml"):
        load_spec(tmp_path / "missing.toml")
