"""What a run leaves: the result object, its Parquet files, output folders and figures.

May import :mod:`swarmfield.metrics` and everything below it; never the engine.
"""
