# Local hooks only: pre-commit's default hooks fetch from public git hosts, out of reach here.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff
        entry: .venv/bin/ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy
        entry: scripts/typecheck.sh
        language: system
        pass_filenames: false
        types: [python]
