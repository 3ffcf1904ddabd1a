# The same search as case1-falsify, with the decentralized safety filter on (controller.safety: cbf):
# does any start in the box, at any speed in 8-12 m/s, still break the security distance?
scenario: case1
name: case1-falsify-cbf
description: "The same search with controller.safety: cbf"
seed: 7
set:
  controller.safety: cbf
perturb:
  position: {box: 0.5}
falsify:
  space:
    swarm.formation.ring.speed: [8.0, 12.0]
  budget: 400
