# Gains for the thesis's Case I (r = 8 m, 10 m/s): the fastest convergence that never breaks the
# security distance (nor an obstacle's clearance), over k, the repulsive gain k_r and its exponent p.
# The thesis's own gains (k = 5, k_r = 1, p = 1) converge in 2.202 s and violate c = 1 m.
scenario: case1
name: case1-tune
description: "Case I gains k, k_r, p: fastest convergence with no violation"
seed: 1
tune:
  parameters:
    controller.k: {range: [1.0, 20.0]}
    controller.repulsive.gain: {range: [0.1, 10.0], log: true}
    controller.repulsive.p: {range: [1, 3], integer: true}
  objective: {metric: convergence_time}
  constraints:
    - min_distance >= security_distance
    - obstacle_violation == false
  trials: 40
