"""A small synthetic graph shared by the graph tests (built once per session)."""

from __future__ import annotations

import pytest

from kinesics.graph import GraphConfig, build_graph
from tests.graph.synthetic import sine_take


@pytest.fixture(scope="session")
def takes():
    """Three synthetic takes, the last one walking and turning."""
    return [sine_take(40.0, seed=0), sine_take(40.0, seed=1), sine_take(40.0, seed=2, walk=0.2)]


@pytest.fixture(scope="session")
def graph(takes):
    """Their motion graph with default settings."""
    return build_graph(takes, names=["a", "b", "c"], config=GraphConfig())
