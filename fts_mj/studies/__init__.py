"""Work made of many runs: parameter sweeps, the dynamics audit and the benchmarks. They call
:func:`fts_mj.api.simulate`, so they sit above the api layer."""
