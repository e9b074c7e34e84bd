# Fig. 5: AO convergence from a cold start, every scheme on the same 106 slots
# (5 flights: seed 0 = the scenario's starts, 1..4 random boundary entries; every 30th slot).
kind: slot-sweep
seeds: {start: 0, count: 5}
schemes: [exact, paper, fairness, mrt, random-ps]
options: {stride: 30, warm_start: false}
