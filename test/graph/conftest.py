"""Fixtures of the graph tests (the suite-wide ones are in test/conftest.py)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from helpers.driver_probe import Probe


@pytest.fixture
def probe(ros_domain_id: int) -> Iterator[Probe]:
    """A probe node on the test's domain that talks to magnet driver 1."""
    probe = Probe(ros_domain_id, drivers=(1,))
    yield probe
    probe.close()
