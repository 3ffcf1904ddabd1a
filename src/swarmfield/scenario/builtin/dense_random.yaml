# A dense random start: 200 agents uniform in a 40 m x 40 m square (z = 0),
# no two closer than 1.2 m (security distance 1 m), with random velocities
# (5 m/s along x plus 3 m/s of noise per axis in the plane), all re-aligning
# to v* = (5, 0, 0). Seeded: the same seed gives the same start.
name: dense_random
description: "200 agents from a dense random start re-aligning to one velocity"
seed: 7
duration: 8.0
dt: 0.01
integrator: rk4
convergence_tolerance: 0.05
swarm:
  formation:
    random: {count: 200, size: [40, 40, 0], min_separation: 1.2, velocity: [5, 0, 0], velocity_noise: 3.0}
  mass: 1.0
  security_distance: 1.0
  max_acceleration: 10.0
controller:
  law: thesis
  k: 5.0
  repulsive: {type: sinusoidal, gain: 1.0, p: 1}
targets:
  - velocity: [5, 0, 0]
