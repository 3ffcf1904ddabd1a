# Thesis Case II (Sec. 2.6): the Case I swarm given v1* = (-5, -1, 0), then
# v2* = (1, 1, 0) from the first instant it has converged to v1*
# (reading R8, docs/method.md). Sinusoidal potential, as in Figs. 2.8-2.10.
name: case2
description: "Thesis Case II: Case I, then a second target once converged"
duration: 6.0
dt: 0.001
integrator: rk4
convergence_tolerance: 0.05
swarm:
  formation:
    ring: {count: 5, radius: 8.0, speed: 10.0}
  mass: 1.0
  security_distance: 1.0
  max_acceleration: 10.0
controller:
  law: thesis
  k: 5.0
  repulsive: {type: sinusoidal, gain: 1.0, p: 1}
targets:
  - velocity: [-5, -1, 0]
  - velocity: [1, 1, 0]
    after: converged
