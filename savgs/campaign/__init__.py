"""Campaigns: hundreds to thousands of deterministic runs (§4 scenarios under sweeps, resynthesised
weights and parameter spread; fleet replay of recorded logs) on Dask distributed.

One module per job: ``spec`` (the campaign file and its runs), ``execute`` (one run on a worker),
``store`` (the JSON lines results table), ``engine`` (the cluster, submission, retries, streaming),
``report`` (distributions, worst case, sweeps, fleet summary). ``savgs campaign`` is the command.
"""
