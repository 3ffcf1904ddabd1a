# swarmfield falsify docs/examples/dense-crowd-falsify.yaml: the worst dense crowd for the backup
# filter. Searched: each lattice's spacing (1.01 to 1.6 security distances: the start at rest is in
# the safe set), where the second group sits (ahead of the first, offset up to 4 m sideways and up
# or down; never overlapping it), and both target velocities (speeds up to 8 m/s, the declared
# bound: the first group's x and y within +-5.6 m/s, the second's x, y and z within +-4.6 m/s;
# head-on, crossing, converging or diverging). The record in docs/laws.md gives the budget, worst margin and violations.
scenario: dense-crowd.yaml
name: dense-crowd-falsify
description: "Dense 3-D crowds behind the backup filter: spacing, geometry and target speeds"
seed: 11
falsify:
  space:
    swarm.formation.groups.0.lattice.spacing: [1.01, 1.6]
    swarm.formation.groups.1.lattice.spacing: [1.01, 1.6]
    swarm.formation.groups.1.lattice.center.0: [3.2, 6.5]
    swarm.formation.groups.1.lattice.center.1: [-4.0, 4.0]
    swarm.formation.groups.1.lattice.center.2: [-4.0, 4.0]
    targets.0.groups.0.0: [-5.6, 5.6]
    targets.0.groups.0.1: [-5.6, 5.6]
    targets.0.groups.1.0: [-4.6, 4.6]
    targets.0.groups.1.1: [-4.6, 4.6]
    targets.0.groups.1.2: [-4.6, 4.6]
  budget: 40
