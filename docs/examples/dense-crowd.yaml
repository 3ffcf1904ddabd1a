# Two 4 x 4 x 4 lattices of agents at rest, 1.1 security distances apart, sent through each other:
# a dense 3-D crowd behind the backup safety filter (docs/laws.md, "Which pairs are guarded").
name: dense-crowd
description: "Two dense 3-D lattices through each other behind the backup filter"
duration: 2.0
dt: 0.05
integrator: rk4
convergence_tolerance: 0.05
swarm:
  formation:
    groups:
      - lattice: {shape: [4, 4, 4], spacing: 1.1, center: [-2.8, 0.0, 0.0]}
      - lattice: {shape: [4, 4, 4], spacing: 1.1, center: [2.8, 0.3, 0.2]}
  mass: 1.0
  security_distance: 1.0
  max_acceleration: 10.0
controller:
  law: thesis
  k: 5.0
  repulsive: {type: sinusoidal, gain: 1.0, p: 1}
  safety: cbf
  cbf: {max_speed: 8.0}
targets:
  - groups: [[8.0, 0.0, 0.0], [-8.0, 0.0, 0.0]]
