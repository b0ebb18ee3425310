"""Job machinery around the gain search (:mod:`quadsmc_gym.tune` holds the search science).

* :mod:`.sweep`: a grid of tuning jobs (TOML/JSON), a resumable results store (one JSON per
  job, written atomically; ``results.csv``), run in local processes or on a Dask cluster;
* :mod:`.cli`: the ``quadsmc tune`` and ``quadsmc sweep`` sub-commands.
"""
