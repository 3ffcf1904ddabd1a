"""Scenarios as users write them: loading, ``--set`` overrides, checks, messages, generators, built-ins.

May import :mod:`swarmfield.config`, :mod:`swarmfield.errors` and :mod:`swarmfield.registry`.
Checks that belong to one component (a law's parameters, a vehicle's envelope) are
that component's ``check``, reached through its registry, never imported here.
"""
