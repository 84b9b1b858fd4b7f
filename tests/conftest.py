"""Shared pytest configuration."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """A ``benchmark`` test is also ``slow``: ``pytest -m "not slow"`` (the fast subset) replaces the
    default ``-m 'not benchmark'`` of pyproject.toml, and must not pick long runs up either."""
    for item in items:
        if item.get_closest_marker("benchmark") is not None:
            item.add_marker(pytest.mark.slow)
