# Thesis obstacle case (Sec. 2.7.1): two agents at (-7, 0) and (7, 0) flying
# head-on at 10 m/s along x, two obstacles at (-1, 1) and (1, 1), target
# v* = (0, 2, 0); k = 6 (the text's "k_s = 6", reading R3, docs/method.md),
# k_r = 4, k_o = 2, s = 2; p = 1, b_i = c_i = 1 m and u_max/m = 10 m/s^2
# (not given in the text, reading R8, docs/method.md).
name: obstacles
description: "Thesis Sec. 2.7.1: two agents head-on between two point obstacles"
duration: 5.0
dt: 0.001
integrator: rk4
convergence_tolerance: 0.05
swarm:
  positions: [[-7, 0, 0], [7, 0, 0]]
  velocities: [[10, 0, 0], [-10, 0, 0]]
  mass: 1.0
  security_distance: 1.0
  obstacle_clearance: 1.0
  max_acceleration: 10.0
controller:
  law: thesis
  k: 6.0
  repulsive: {type: sinusoidal, gain: 4.0, p: 1}
  obstacle: {type: sinusoidal, gain: 2.0, p: 2}
targets:
  - velocity: [0, 2, 0]
obstacles:
  - position: [-1, 1, 0]
  - position: [1, 1, 0]
