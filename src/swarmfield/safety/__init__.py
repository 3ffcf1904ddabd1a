"""Safety between the law and the vehicle: the CBF filter and its forms, the small QP, saturation.

May import :mod:`swarmfield.sensing`, :mod:`swarmfield.config` and below.
"""
