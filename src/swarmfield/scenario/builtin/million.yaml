# A million agents: uniform in a 720 m cube at least 1 m apart (a mean
# nearest-neighbour spacing of about 2.3 m), migrating at 5 m/s with 1 m/s
# of noise, told to turn to (-5, -1, 0) m/s. The thesis's sinusoidal law,
# exact neighbours at every RK4 stage. Five agents are recorded every 5th
# step; the metrics still see every agent at every step. About 30 s on 2
# cores (half of it making the swarm and compiling).
name: million
description: "10^6 agents in a 720 m cube, sinusoidal law, 50 steps, 5 agents recorded"
seed: 0
duration: 0.05
dt: 0.001
integrator: rk4
swarm:
  formation:
    random: {count: 1000000, size: [720, 720, 720], min_separation: 1.0, velocity: [5, 0, 0], velocity_noise: 1.0}
  security_distance: 1.0
  max_acceleration: 10.0
controller:
  law: thesis
  k: 5.0
  repulsive: {type: sinusoidal, gain: 1.0, p: 1}
targets:
  - velocity: [-5, -1, 0]
recording:
  every: 5
  agents: [0, 1, 2, 3, 4]
