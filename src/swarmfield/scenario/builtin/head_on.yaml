# Two groups of 100 agents (10 x 10 lattices, 3 m apart, in the z = 0 plane)
# flying head-on at 5 m/s, rows aligned so that every agent meets one of the
# other group exactly head-on. Each group keeps its own target velocity.
name: head_on
description: "Two groups of 100 crossing head-on at 5 m/s"
duration: 14.0
dt: 0.01
integrator: rk4
convergence_tolerance: 0.05
swarm:
  formation:
    groups:
      - lattice: {shape: [10, 10], spacing: 3.0, center: [-40, 0, 0], velocity: [5, 0, 0]}
      - lattice: {shape: [10, 10], spacing: 3.0, center: [40, 0, 0], velocity: [-5, 0, 0]}
  mass: 1.0
  security_distance: 1.0
  max_acceleration: 10.0
controller:
  law: thesis
  k: 5.0
  repulsive: {type: sinusoidal, gain: 1.0, p: 1}
targets:
  - groups: [[5, 0, 0], [-5, 0, 0]]
