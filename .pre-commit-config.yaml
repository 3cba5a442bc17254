# pre-commit hooks (`pre-commit install`, then they run on the files of each commit;
# `pre-commit run --all-files` runs them on the tree). Ruff comes from PyPI at the
# version the dev extra installs; its settings are those of pyproject.toml.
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
      # numpy docstring conventions (pydocstyle, `convention = "numpy"` in pyproject.toml)
      # for the packages; summaries are phrases ("The compiled QP ..."), not imperatives
      # (D401), and dunder methods need no docstring of their own (D105).
      - id: numpy-docstrings
        name: numpy docstrings (ruff pydocstyle)
        language: python
        additional_dependencies: ["ruff==0.17.7"]
        entry: ruff check --force-exclude --select D --ignore D105,D401
        types_or: [python, pyi]
        files: ^(hybrid_deepc|problems|solvers_bench)/
