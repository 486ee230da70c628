"""The test suite's shared code, imported as ``helpers`` (pytest.ini puts test/ on the path).

- :mod:`helpers.domains`: the suite's ROS domains and a lease of one.
- :mod:`helpers.commands`: ``multicam`` command lines (``multicam_run_argv``, ...) and
  running them in a process of their own.
- :mod:`helpers.processes`: finding a run's processes; waiting for its bag to grow.
- :mod:`helpers.checkpoints`: tiny networks, checkpoints and toy trainings.
- :mod:`helpers.driver_probe`: a probe node that talks to the magnet drivers; node processes.
- :mod:`helpers.fault_suite`, :mod:`helpers.ros2_control_stand_in`: stand-in actuation
  stacks that inject faults (docs/safety.md); :mod:`helpers.graph_faults`: faults inside
  the graph.
- :mod:`helpers.metrics_records`, :mod:`helpers.metrics_bag`: synthetic runs and bags.
- :mod:`helpers.core_reference`: the env's reference results (``test/data``).
- :mod:`helpers.repo`: where the repository is and what it holds.
"""
