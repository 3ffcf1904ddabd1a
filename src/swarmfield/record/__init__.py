"""The record of a run: :class:`~swarmfield.record.result.SimulationResult` and its Parquet files.

Sits below :mod:`swarmfield.metrics` (a metric reads a record) and above the components; imports
no metric, engine or presentation code.
"""
