"""The scenario schema: every pydantic model of a scenario file, and ``StrictModel``.

May import :mod:`swarmfield.errors` and :mod:`swarmfield.registry` only.
"""
