# Thesis Case I (sinusoidal potential, no safety filter) at r = 8 m: every agent's start perturbed
# within 0.5 m (each component, in the plane) and the ring speed anywhere in 8-12 m/s.
# swarmfield falsify searches this space for the start with the least safety margin.
scenario: case1
name: case1-falsify
description: "Case I without the filter: worst start within 0.5 m, speed 8-12 m/s"
seed: 7
perturb:
  position: {box: 0.5}
falsify:
  space:
    swarm.formation.ring.speed: [8.0, 12.0]
  budget: 400
