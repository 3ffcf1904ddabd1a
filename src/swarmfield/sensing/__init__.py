"""What an agent senses: nearest-neighbour searches, cell lists, neighbourhoods, perception, obstacles.

May import :mod:`swarmfield.config` and below.
"""
