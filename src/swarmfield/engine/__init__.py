"""The engine: closed loops (reference, sensed, compiled), the plant, recording, and the run.

May import every layer below it (:mod:`swarmfield.metrics`, :mod:`swarmfield.record`, the
components and :mod:`swarmfield.scenario`), never presentation: observers and a progress display
come in through its own protocols (:mod:`swarmfield.engine.progress`).
"""
