"""``flightstack sweep``: Monte Carlo campaigns of real lockstep flights (docs/robustness.md).

- :mod:`.campaign`: the campaign file (schema, distributions, the parameter registry), its
  hash, and the sample -> mission (+ simulator override) expansion; pure, no I/O but reading
  the campaign's files;
- :mod:`.worker`: fly one sample through :func:`flightstack.runtime.run.fly_mission` and return
  its compact row;
- :mod:`.runners`: the local process pool, Dask (LocalCluster or an existing scheduler), the
  progress display, Ctrl-C and ``--resume``;
- :mod:`.results`: the row layout, the append-only row journal and the Parquet table;
- :mod:`.report`: counts, Wilson intervals, worst cases, figures, the Markdown page;
- :mod:`.cli`: ``flightstack sweep CAMPAIGN | report DIR | replay DIR INDEX``.
"""
