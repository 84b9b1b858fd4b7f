"""Shared pytest configuration."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest
from hypothesis import settings

# Property tests draw the same examples in every run (CI must not turn red on a newly drawn
# example); HYPOTHESIS_PROFILE=explore draws fresh ones, to look for new counterexamples.
settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, max_examples=400)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """A ``benchmark`` test is also ``slow``: ``pytest -m "not slow"`` (the fast subset) replaces the
    default ``-m 'not benchmark'`` of pyproject.toml, and must not pick long runs up either."""
    for item in items:
        if item.get_closest_marker("benchmark") is not None:
            item.add_marker(pytest.mark.slow)
