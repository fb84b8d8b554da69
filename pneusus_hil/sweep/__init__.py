"""Scenario sweeps: a grid or Monte Carlo campaign of closed-loop runs on Dask, resumable.

* :mod:`~pneusus_hil.sweep.spec` reads a sweep TOML (a base scenario, controllers, rates, grid
  axes and Monte Carlo distributions over dotted paths of the scenario-file schema) and plans
  one :class:`~pneusus_hil.sweep.run.RunSpec` per run, every one validated before anything
  runs.
* :mod:`~pneusus_hil.sweep.identity` names a run by the content hash of its resolved
  specification and of the code that computes it.
* :mod:`~pneusus_hil.sweep.run` is what a worker executes: one run, or a batch of runs.
* :mod:`~pneusus_hil.sweep.store` keeps one small JSON file per finished run, written
  atomically, so an interrupted sweep resumes where it stopped.
* :mod:`~pneusus_hil.sweep.engine` batches the runs that are not stored yet and executes them
  in this process or on Dask distributed (a ``LocalCluster`` or a scheduler address).
* :mod:`~pneusus_hil.sweep.table` and :mod:`~pneusus_hil.sweep.summary` turn the records into
  the Parquet/CSV table, the Markdown summary and the figures.

The road suite (:mod:`pneusus_hil.suite`) runs its jobs through the same engine.
"""
