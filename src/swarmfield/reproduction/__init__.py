"""``swarmfield reproduce``: the thesis's Chapter 2 recomputed (its cases, r_min, the N study) in one report.

May import the studies (r_min, the executor), the view, the engine and everything below; only the
CLI imports it.
"""
