# swarmfield falsify docs/examples/dense-crowd-falsify.yaml: the worst dense crowd for the backup
# filter. Searched: each lattice's spacing (1.01 to 1.6 security distances: the start at rest is in
# the safe set), where each group sits (the run-up before they meet, 0.4 m to about 17 m; the
# second group offset up to 4 m sideways and up or down; never overlapping), and both target
# velocities (speeds up to 8 m/s, the declared bound: the first group's x and y within +-5.6 m/s,
# the second's x, y and z within +-4.6 m/s; head-on, crossing, converging or diverging). 3 s: the
# groups, at 7-8 m/s after their run-up, meet inside it. The record in docs/laws.md gives the
# command, the budget, the worst margin and the violations found.
scenario: dense-crowd.yaml
name: dense-crowd-falsify
description: "Dense 3-D crowds behind the backup filter: spacing, run-up, geometry and target speeds"
seed: 11
set:
  duration: 3.0
falsify:
  space:
    swarm.formation.groups.0.lattice.spacing: [1.01, 1.6]
    swarm.formation.groups.1.lattice.spacing: [1.01, 1.6]
    swarm.formation.groups.0.lattice.center.0: [-10.0, -2.8]
    swarm.formation.groups.1.lattice.center.0: [3.2, 10.0]
    swarm.formation.groups.1.lattice.center.1: [-4.0, 4.0]
    swarm.formation.groups.1.lattice.center.2: [-4.0, 4.0]
    targets.0.groups.0.0: [-5.6, 5.6]
    targets.0.groups.0.1: [-5.6, 5.6]
    targets.0.groups.1.0: [-4.6, 4.6]
    targets.0.groups.1.1: [-4.6, 4.6]
    targets.0.groups.1.2: [-4.6, 4.6]
  budget: 1000
