# pre-commit install: ruff and mypy (the versions requirements.lock pins, from the project's venv)
# and the dashboard's type check before every commit; the same checks run in the tests (tests/test_lint.py)
# and in the dashboard build.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff
        entry: .venv/bin/python -m ruff check
        language: system
        types: [python]
      - id: mypy
        name: mypy (backend)
        entry: .venv/bin/python -m mypy
        language: system
        files: ^backend/
        pass_filenames: false
      - id: tsc
        name: dashboard type check
        entry: npm run --silent typecheck
        language: system
        files: ^frontend/src/
        pass_filenames: false
