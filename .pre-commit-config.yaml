# Optional local hooks running the same tools, at the same versions, as `make test`:
# they use .venv (create it with `make venv`), so they need no download of their own.
# Enable with `.venv/bin/pip install pre-commit && .venv/bin/pre-commit install`.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, jupyter]
        files: ^(jaxpbr|tests|benchmarks|notebooks|scripts)/
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types_or: [python, jupyter]
        files: ^(jaxpbr|tests|benchmarks|notebooks|scripts)/
      - id: mypy
        name: mypy (jaxpbr)
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        files: ^(jaxpbr/|pyproject\.toml$)
      - id: notebooks-paired
        name: notebooks paired, in sync and stripped
        entry: .venv/bin/python -m pytest -q -p no:cacheprovider -m notebooks tests/test_notebooks.py -k "not executes"
        language: system
        pass_filenames: false
        files: ^notebooks/
