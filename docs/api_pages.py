"""Write one API page per module of :mod:`hybrid_deepc` before Sphinx reads the sources.

Every public object is documented once, where users import it from: a class
that a sub-package lists in its ``__all__`` (``hybrid_deepc.model.HybridMPC``)
is documented on that package's page, and left out of the page of the module
that defines it (autodoc records the defining path as its canonical name, so
references to either path resolve). Everything else is documented on the page
of the module that defines it. The top-level package re-exports the most used
names; its page links to where they are documented.
"""

from __future__ import annotations

import importlib
import pkgutil
import shutil
from pathlib import Path
from types import ModuleType

PACKAGE = "hybrid_deepc"


def all_modules() -> list[ModuleType]:
    """The package and every public module below it, imported, in name order.

    Raises
    ------
    ImportError
        When a module needs a package that is not installed (the reference
        documents every module: install the extras, as ``make docs`` does).
    """
    root = importlib.import_module(PACKAGE)
    names = [PACKAGE] + [
        info.name
        for info in pkgutil.walk_packages(root.__path__, prefix=f"{PACKAGE}.")
        if not any(part.startswith("_") for part in info.name.split("."))
    ]
    modules = []
    for name in sorted(names):
        try:
            modules.append(importlib.import_module(name))
        except ImportError as error:
            raise ImportError(
                f"the API reference imports {name}, which needs {error.name or error}: "
                "install every extra first (pip install -e '.[all]'; make docs does)"
            ) from error
    return modules


def is_package(module: ModuleType) -> bool:
    return hasattr(module, "__path__")


def public_homes(modules: list[ModuleType]) -> dict[int, str]:
    """``id(object) -> module`` for the objects a sub-package re-exports (the deepest wins)."""
    homes: dict[int, str] = {}
    for module in sorted(modules, key=lambda module: module.__name__.count(".")):
        if is_package(module) and module.__name__ != PACKAGE:
            for name in getattr(module, "__all__", ()):
                homes[id(getattr(module, name))] = module.__name__
    return homes


def page(module: ModuleType, modules: list[ModuleType], homes: dict[int, str]) -> str:
    """The reStructuredText of one module's page."""
    name = module.__name__
    lines = [name, "=" * len(name), "", f".. automodule:: {name}"]
    if name == PACKAGE:
        lines.append("   :no-members:")
    elif is_package(module):
        listed = [
            item
            for item in getattr(module, "__all__", ())
            if homes.get(id(getattr(module, item))) == name
        ]
        lines += [f"   :members: {', '.join(listed)}"] if listed else ["   :no-members:"]
    else:
        moved = [
            item
            for item, value in vars(module).items()
            if homes.get(id(value), name) != name and getattr(value, "__module__", None) == name
        ]
        lines += ["   :members:", "   :ignore-module-all:"]
        lines += [f"   :exclude-members: {', '.join(sorted(moved))}"] if moved else []
    children = [other.__name__ for other in modules if other.__name__.rpartition(".")[0] == name]
    if children:
        lines += ["", ".. rubric:: Modules", "", ".. toctree::", "   :maxdepth: 1", ""]
        lines += [f"   {child}" for child in children]
    return "\n".join(lines) + "\n"


def write_pages(out: Path) -> None:
    """(Re)write the pages into ``out``, one ``<module>.rst`` each."""
    modules = all_modules()
    homes = public_homes(modules)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    for module in modules:
        (out / f"{module.__name__}.rst").write_text(page(module, modules, homes))
