"""The engine: closed loops (reference, sensed, compiled), the plant, recording, and the run.

May import every layer below it (:mod:`swarmfield.results`, :mod:`swarmfield.metrics`, the
components and :mod:`swarmfield.scenario`); only studies and the CLI import it.
"""
