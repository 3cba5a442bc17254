# pre-commit hooks (`pre-commit install`, then they run on the files of each commit;
# `pre-commit run --all-files` runs them on the tree). Ruff comes from PyPI at the
# version the dev extra installs; its settings are those of pyproject.toml (the numpy
# docstring rules, pydocstyle's D with `convention = "numpy"`, among them: for the packages).
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        language: python
        additional_dependencies: ["ruff==0.17.7"]
        entry: ruff check --force-exclude --fix
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        language: python
        additional_dependencies: ["ruff==0.17.7"]
        entry: ruff format --force-exclude
        types_or: [python, pyi]
