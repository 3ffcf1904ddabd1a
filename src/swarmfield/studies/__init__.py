"""Questions over many runs: the reproduction, r_min, the law comparison, degradation, benchmarks.

May import the engine and everything below; only the CLI imports a study.
"""
