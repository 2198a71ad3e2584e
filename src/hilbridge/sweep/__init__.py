"""Monte Carlo sweeps over the configuration: ``hilbridge sweep SPEC.toml``.

A sweep spec (TOML) names a base configuration, fixed overrides, one or more grids over
dotted config keys (the names ``--set`` uses), per-row random draws, and seeds. It expands
into rows; each row is one run of the offline simulator or of the lockstep HIL loop, and
gives one result row with every parameter and every metric.

Modules: :mod:`~hilbridge.sweep.spec` (parse, expand, validate: pure, no Dask),
:mod:`~hilbridge.sweep.run` (one row: the task a Dask worker executes),
:mod:`~hilbridge.sweep.store` (Parquet / CSV results, written incrementally, resumable),
:mod:`~hilbridge.sweep.execute` (Dask: local cluster or ``--scheduler``),
:mod:`~hilbridge.sweep.report` (tables; figures through :mod:`hilbridge.plots.sweep`).
Dask and pyarrow (the ``sweep`` extra) are imported only inside the functions that need
them, so nothing here weighs on the controller.
"""
