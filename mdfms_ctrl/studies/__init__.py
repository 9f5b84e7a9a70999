"""Studies of a design: the seed's paper, figures, sweeps, the report and benchmarks.

``paper``     the seed's study reproduced and its claims checked
``plotting``  figures of results and shapers
``sweep``     robustness sweeps on local processes or a Dask cluster
``report``    the one-command HTML report
``bench``     speed benchmarks
"""
