"""The ROS domains of the test suite (conftest.py leases them; tests that start graphs of
their own take theirs from here).

Domain ids 100-229, each held under the same machine-wide lock as ``multicam run``'s, so
that two test runs on one machine (two checkouts, CI beside a session) never share one.
"""

TEST_DOMAIN_IDS = tuple(range(100, 230))
