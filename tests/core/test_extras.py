"""Optional packages: a missing one is a MissingExtraError that names the extra to install.

Missing packages are simulated in a fresh interpreter by ``sys.modules[name] =
None`` (the import then fails as if the package were not installed), so these
tests run the same with or without the extras.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

from hybrid_deepc.errors import HybridDeepcError, MissingExtraError
from hybrid_deepc.extras import EXTRA_MODULES, requires_extra

PYPROJECT = Path(__file__).resolve().parents[2] / "pyproject.toml"


def run_without(modules: list[str], code: str) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a fresh interpreter in which ``modules`` cannot be imported."""
    hide = "".join(f"sys.modules[{name!r}] = None\n" for name in modules)
    return subprocess.run(
        [sys.executable, "-c", f"import sys\n{hide}{code}"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


@pytest.mark.core
def test_a_missing_module_of_the_extra_becomes_a_typed_error_naming_the_install() -> None:
    with pytest.raises(MissingExtraError) as caught:
        with requires_extra("mujoco", "MujocoPlant"):
            raise ModuleNotFoundError("No module named 'mujoco'", name="mujoco")
    error = caught.value
    assert isinstance(error, HybridDeepcError) and isinstance(error, ImportError)
    assert (error.extra, error.name) == ("mujoco", "mujoco")
    assert str(error) == (
        "MujocoPlant needs the optional package 'mujoco': pip install 'hybrid-deepc[mujoco]'"
    )


@pytest.mark.core
def test_a_module_the_extra_does_not_install_is_not_relabelled() -> None:
    with pytest.raises(ModuleNotFoundError) as caught:
        with requires_extra("mujoco"):
            raise ModuleNotFoundError("No module named 'casadi'", name="casadi")
    assert not isinstance(caught.value, MissingExtraError)
    # a narrower extra's error keeps its advice when the outer extra lacks the module
    with pytest.raises(MissingExtraError) as kept:
        with requires_extra("pogox"):
            with requires_extra("cvxpy"):
                raise ModuleNotFoundError("No module named 'cvxpy'", name="cvxpy")
    assert kept.value.extra == "cvxpy"


@pytest.mark.core
def test_a_wider_extra_takes_over_the_advice_of_a_narrower_one() -> None:
    with pytest.raises(MissingExtraError) as caught:
        with requires_extra("pogox", "hybrid-deepc pogox"):
            with requires_extra("mujoco"):
                raise ModuleNotFoundError("No module named 'mujoco.viewer'", name="mujoco.viewer")
    assert (caught.value.extra, caught.value.name) == ("pogox", "mujoco")
    assert "pip install 'hybrid-deepc[pogox]'" in str(caught.value)


@pytest.mark.core
@pytest.mark.parametrize(
    ("module", "hidden", "extra"),
    [
        ("hybrid_deepc.plants.mujoco", "mujoco", "mujoco"),
        ("hybrid_deepc.plants.px4", "pymavlink", "px4"),
        ("hybrid_deepc.backends.cvxpy_", "cvxpy", "cvxpy"),
    ],
)
def test_library_modules_with_optional_packages_name_their_extra(
    module: str, hidden: str, extra: str
) -> None:
    result = run_without(
        [hidden],
        f"from hybrid_deepc.errors import MissingExtraError\n"
        f"try:\n    import {module}\n"
        f"except MissingExtraError as error:\n    print(error.extra, error.name)\n",
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == [extra, hidden]


@pytest.mark.core
def test_the_core_imports_and_lists_backends_without_cvxpy() -> None:
    result = run_without(
        ["cvxpy", "mujoco", "pymavlink", "casadi", "matplotlib"],
        "import hybrid_deepc\nfrom hybrid_deepc.backends import available_backends\n"
        "print(' '.join(available_backends()))\n",
    )
    assert result.returncode == 0, result.stderr
    names = result.stdout.split()
    assert {"osqp", "clarabel", "piqp", "daqp"} <= set(names)
    assert not any(name.startswith("cvxpy") for name in names)


@pytest.mark.integration
@pytest.mark.core
@pytest.mark.parametrize(
    ("arguments", "hidden", "extra"),
    [
        (["pogox", "compare", "--terrain", "mattress"], "mujoco", "pogox"),
        (["bench", "--out", "unused"], "casadi", "bench"),
        (["bench-mhe"], "tqdm", "bench"),
        (["bench-predictors"], "tqdm", "bench"),
        (["lti-demo", "--samples", "600", "--out", "unused"], "matplotlib", "plot"),
    ],
)
def test_commands_without_their_extra_fail_with_one_line(
    arguments: list[str], hidden: str, extra: str
) -> None:
    result = run_without(
        [hidden], f"from hybrid_deepc.cli import main\nsys.exit(main({arguments!r}))\n"
    )
    assert result.returncode == 2, result.stderr
    message = re.fullmatch(
        rf"hybrid-deepc: error: hybrid-deepc {arguments[0]} needs the optional package "
        rf"'(\w+)': pip install 'hybrid-deepc\[{extra}\]'",
        result.stderr.strip(),
    )
    assert message, result.stderr
    # the hidden module, or one the extra installs that is missing here before it
    assert message[1] in EXTRA_MODULES[extra]


@pytest.mark.core
def test_python_m_solvers_bench_is_the_guarded_bench_command() -> None:
    result = run_without(
        ["tqdm"],
        "import runpy\nsys.argv = ['solvers_bench', '--out', 'unused']\n"
        "runpy.run_module('solvers_bench', run_name='__main__')\n",
    )
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip() == (
        "hybrid-deepc: error: hybrid-deepc bench needs the optional package 'tqdm': "
        "pip install 'hybrid-deepc[bench]'"
    )


@pytest.mark.core
def test_help_lists_every_command_without_importing_their_modules() -> None:
    result = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys\nfrom hybrid_deepc.cli import main\ntry:\n    main(['--help'])\n"
            "except SystemExit:\n    pass\n"
            "print('imported:', *sorted(m for m in sys.modules if m.split('.')[0] in "
            "('problems', 'solvers_bench', 'mujoco', 'matplotlib', 'cvxpy') and '.' in m))\n",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    for command, words in (
        ("bench", "benchmark compiled QPs"),
        ("bench-mhe", "time one PogoX MHE update"),
        ("lti-demo", "fit the data-driven predictors"),
        ("pogox", "PogoX in MuJoCo"),
    ):
        assert re.search(rf"^    {command}\s+{words}", result.stdout, flags=re.M), command
    # the entry points' declarations only (problems.commands, solvers_bench.commands)
    assert result.stdout.splitlines()[-1].split() == [
        "imported:",
        "problems.commands",
        "solvers_bench.commands",
    ]


@pytest.mark.integration
@pytest.mark.core
def test_commands_without_their_extra_stay_listed() -> None:
    result = run_without(
        ["mujoco", "tqdm", "matplotlib"],
        "from hybrid_deepc.cli import main\nsys.exit(main(['--help']))\n",
    )
    assert result.returncode == 0, result.stderr
    for command in ("bench", "bench-mhe", "bench-predictors", "lti-demo", "pogox"):
        assert re.search(rf"^    {command}\b", result.stdout, flags=re.M), command
    assert "pip install 'hybrid-deepc[pogox]'" in " ".join(result.stdout.split())  # as wrapped


def _requirement_names(extra: str, extras: dict[str, list[str]]) -> set[str]:
    """Distribution names an extra installs, its references to other extras resolved."""
    names: set[str] = set()
    for requirement in extras[extra]:
        name, _, rest = re.match(r"([A-Za-z0-9_.-]+)(\[([^\]]*)\])?", requirement).groups()
        if name == "hybrid-deepc":
            for inner in rest.split(","):
                names |= _requirement_names(inner.strip(), extras)
        else:
            names.add(name.lower().replace("_", "-"))
    return names


def test_extra_modules_match_the_extras_of_pyproject() -> None:
    """EXTRA_MODULES names, per extra, the modules of exactly the distributions pyproject lists.

    Needs every extra installed (the dev environment) to map modules to distributions.
    """
    extras = tomllib.loads(PYPROJECT.read_text())["project"]["optional-dependencies"]
    assert set(EXTRA_MODULES) == set(extras) - {"docs", "all", "dev"}
    providers = {
        module: {dist.lower().replace("_", "-") for dist in dists}
        for module, dists in packages_distributions().items()
    }
    for extra, modules in EXTRA_MODULES.items():
        required = _requirement_names(extra, extras)
        # each module comes from a listed distribution, each listed distribution gives a module
        assert all(providers[module] & required for module in modules), extra
        assert all(any(dist in providers[module] for module in modules) for dist in required), extra
