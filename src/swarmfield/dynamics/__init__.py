"""The plant: vehicle models, wind, integrators and faults.

May import :mod:`swarmfield.scenario`, :mod:`swarmfield.config` and below.
"""
