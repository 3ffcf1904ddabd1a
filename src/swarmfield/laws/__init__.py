"""Control laws: the base contract (:mod:`.base`), the thesis's law and its potentials, and the literature's.

One file per law. May import :mod:`swarmfield.sensing`, :mod:`swarmfield.scenario`,
:mod:`swarmfield.config` and below; laws are registered by :mod:`swarmfield.catalogue`.
"""
