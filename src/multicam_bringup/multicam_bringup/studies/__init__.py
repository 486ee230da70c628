"""A study's tasks, the executor that runs them and the one failure policy (docs/scaling.md).

A study (``multicam compare``, ``sweep``, ``select``, ``train-sweep``) is a list of
:class:`~multicam_bringup.studies.executor.Task`: one graph run, episode or training each,
a module-level function with picklable arguments. A command plans its tasks, hands them
to one :class:`~multicam_bringup.studies.executor.Executor` (this process, or Ray with
``--ray ADDRESS``: :mod:`~multicam_bringup.studies.ray_executor`) and writes its own files
from the :class:`~multicam_bringup.studies.executor.Outcome` of each.

- :mod:`~multicam_bringup.studies.executor`: tasks, outcomes, the local executor and the
  failure policy;
- :mod:`~multicam_bringup.studies.ray_executor`: ``--ray``, Ray's session and executor;
- :mod:`~multicam_bringup.studies.graph_runs`: compare's graph runs (a fresh graph each,
  or one warm study graph for many: :mod:`~multicam_bringup.studies.warm_graph`);
- :mod:`~multicam_bringup.studies.episodes`: sweep's in-process episode of a model;
- :mod:`~multicam_bringup.studies.selection`: select's core (rows, rules, ranking, report),
  also train-sweep's;
- :mod:`~multicam_bringup.studies.training`: train-sweep's training of one grid point.
"""
