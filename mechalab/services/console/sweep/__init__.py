"""``lab sweep``: thousands of runs over seeds, gains and fault levels on Dask distributed, their
rows in the run database and one Parquet table, and the figures made of them.

* :mod:`.spec` — the sweep as data: grid, seeds, mode; every run checked before any starts;
* :mod:`.runner` — one run (``lab sim``'s code, or ``lab chaos``'s) and its row;
* :mod:`.engine` — the runs on a Dask cluster (local by default), rows stored as they come;
* :mod:`.store` — the database tables and the Parquet file;
* :mod:`.report` — figures against the grid's keys and the robustness curve.
"""
