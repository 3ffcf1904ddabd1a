# Where is the thesis's Case I (sinusoidal potential) safe? Start radius 5-10 m by 0.1 crossed with
# the ring speed 6-14 m/s by 1: 459 runs. Then, for example:
#   swarmfield plot case1-safety-map-sweep --x swarm.formation.ring.radius \
#       --y swarm.formation.ring.speed --z min_distance
# draws the minimum distance with the security contour and the r_min curve per speed.
scenario: case1
name: case1-safety-map
description: "Case I, start radius 5-10 m x ring speed 6-14 m/s: the safe region and r_min per speed"
seed: 1
axes:
  swarm.formation.ring.radius: {grid: "5:10:0.1"}
  swarm.formation.ring.speed: {grid: "6:14:1"}
