"""The ROS domains of the test suite (conftest.py leases them; tests that start graphs of
their own take theirs from here).

Domain ids 100-229, each held under the same machine-wide lock as ``multicam run``'s, so
that two test runs on one machine (two checkouts, CI beside a session) never share one.
"""

from __future__ import annotations

from contextlib import AbstractContextManager

TEST_DOMAIN_IDS = tuple(range(100, 230))


def leased_domain() -> AbstractContextManager[int]:
    """``with leased_domain() as domain_id:`` a domain of the suite's that no other run
    holds, until the block ends."""
    from multicam_bringup.launcher import lease_domain_id

    return lease_domain_id(domain_ids=TEST_DOMAIN_IDS)
