"""``hil sweep``: a scenario in SIL over a grid of configuration values, on a local process pool
or a Dask distributed cluster, into a results table, robustness maps and a report (DESIGN §6)."""
