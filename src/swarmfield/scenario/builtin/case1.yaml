# Thesis Case I (Sec. 2.4-2.5): five agents on a regular pentagon of radius
# 8 m, all flying at 10 m/s toward its centre, re-aligning to v* = (-5, -1, 0).
# The thesis runs it with each of the three repulsive potentials (k = 5,
# k_r = 1, p = 1); the figures show the sinusoidal one, which is set here.
name: case1
description: "Thesis Case I: pentagon of radius 8 m converging on its centre at 10 m/s"
duration: 5.0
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
