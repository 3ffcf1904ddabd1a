"""``swarmfield bench``: timing the engine (exact steps against a baseline and a bandwidth bound, a
busy core, each law's compiled form, batches of small swarms through the study executor).

May import the studies, the engine and everything below; only the CLI imports a benchmark.
"""
