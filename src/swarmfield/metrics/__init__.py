"""Metrics of a run: distances, convergence, effort, the Lyapunov check, per-command and per-fault responses.

May import :mod:`swarmfield.laws`, :mod:`swarmfield.dynamics`, :mod:`swarmfield.sensing`,
:mod:`swarmfield.scenario` and below; never the engine that feeds them.
"""
