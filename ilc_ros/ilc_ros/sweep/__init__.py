"""Parameter sweeps and searches of offline experiments, on Dask distributed.

``scripts/sweep.py`` (:mod:`ilc_ros.sweep.cli`) runs the offline core over a grid, a
random search or an Optuna study of configuration keys:

* :mod:`~ilc_ros.sweep.space` -- ``--param`` specifications and the points of a grid or a
  random search;
* :mod:`~ilc_ros.sweep.plan` -- each point's configuration, made by the project's loader;
* :mod:`~ilc_ros.sweep.task` -- the Dask task: one point and seed, with a per-worker
  cache of Pinocchio models;
* :mod:`~ilc_ros.sweep.drivers` -- the rows to run: a fixed list, or an Optuna study;
* :mod:`~ilc_ros.sweep.execute` -- the cluster (embedded or joined) and the row loop;
* :mod:`~ilc_ros.sweep.store` -- ``results.csv`` (appended row by row) and ``best.yaml``;
* :mod:`~ilc_ros.sweep.objective`, :mod:`~ilc_ros.sweep.report`,
  :mod:`~ilc_ros.sweep.plots` -- scores, the summary table, the PNGs.
"""
