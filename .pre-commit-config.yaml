# Lint before each commit: `pre-commit install` once (pip install -e '.[test]' brings
# pre-commit). The hooks run the project's own pinned tools from the environment (language:
# system), so they need no network; tests/test_lint.py runs the same hooks on every file.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff (pinned rules in pyproject.toml)
        entry: python -m ruff check --no-cache --force-exclude
        language: system
        types: [python]
        exclude: ^(lab/|\.venv/)
      - id: no-weights-only-false
        name: checkpoints load as data (no weights_only=False)
        entry: "weights_only=False"
        language: pygrep
        types: [python]
        exclude: ^(lab/|tests/|\.venv/)
      - id: trailing-whitespace
        name: no trailing whitespace in code and configs
        entry: "[ \t]+$"
        language: pygrep
        files: \.(py|yaml|toml|sh)$
        exclude: ^(\.venv/)
