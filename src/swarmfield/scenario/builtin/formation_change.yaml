# The formation law (swarmfield.formation) and an operator's timeline: 24 UAVs
# scattered over a 60 m square form a 6 x 4 lattice while flying east at 3 m/s,
# change to a ring of radius 15 m once formed, then migrate with the ring to a
# waypoint 150 m away. Slots are assigned by least total squared distance from
# where the swarm is expected to be (assign: optimal), so that paths do not cross;
# the thesis's gaussian potential, as a force, stands by (it never acts here: no
# two agents come near; docs/laws.md shows what happens with assign: index).
name: formation_change
description: "24 agents: lattice, then a ring once formed, then a waypoint"
seed: 7
duration: 120.0
dt: 0.05
integrator: rk4
convergence_tolerance: 0.05
swarm:
  formation:
    random: {count: 24, size: [60, 60, 0], min_separation: 4.0}
  mass: 1.0
  security_distance: 2.0
  max_acceleration: 4.0
controller:
  law: formation
  k: 1.0
  neighbours: 10
  params: {k_p: 1.0, k_a: 1.0}
  repulsive: {type: gaussian, gain: 4.0, p: 1}
commands:
  - at: 0
    velocity: [3, 0, 0]
    formation: {lattice: {shape: [6, 4], spacing: 6.0}, assign: optimal, tolerance: 0.5}
  - at: converged
    formation: {ring: {radius: 15.0}, assign: optimal, tolerance: 0.5}
  - at: converged
    waypoint: {position: [250, 0, 0], speed: 3.0, slow_radius: 20.0}
