# Two square lattices of 100 x 100 agents (spacing 4 m, in the z = 0 plane)
# crossing at 90 degrees at 5 m/s, each group keeping its own target
# velocity (issue #4, item 4). They start 6 m apart at the nearest corner and
# overlap while |5 t - 402| < 396 m, i.e. for 1.2 s < t < 159.6 s. The
# controller is sampled at 20 Hz (zero-order hold), one evaluation per step.
name: lattices_90
description: "Two 10,000-agent lattices crossing at 90 degrees at 5 m/s"
duration: 160.0
dt: 0.05
integrator: rk4
convergence_tolerance: 0.05
swarm:
  formation:
    groups:
      - lattice: {shape: [100, 100], spacing: 4.0, center: [-402, 0, 0], velocity: [5, 0, 0]}
      - lattice: {shape: [100, 100], spacing: 4.0, center: [0, -402, 0], velocity: [0, 5, 0]}
  mass: 1.0
  security_distance: 1.0
  max_acceleration: 10.0
controller:
  law: thesis
  k: 5.0
  repulsive: {type: sinusoidal, gain: 1.0, p: 1}
  sample_period: 0.05
targets:
  - groups: [[5, 0, 0], [0, 5, 0]]
recording:
  every: 20
