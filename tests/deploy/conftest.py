"""Fixtures of the deploy tests; the helpers live in deploy_helpers.py (a unique module name, so
that `import` never picks up another directory's conftest)."""

from deploy_helpers import sessions, start_router  # noqa: F401  (pytest fixtures)
