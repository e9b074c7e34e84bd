# Fig. 8: harvest vs Nt, every scheme on the same 106 slots per point (5 flights: seed 0 = the scenario's
# starts, 1..4 random boundary entries; every 30th slot), warm-started slot to slot.
kind: slot-sweep
seeds: {start: 0, count: 5}
schemes: [exact, paper, fairness, mrt, random-ps]
grid:
  base_station.n_antennas: [2, 4, 6, 8, 10]
options: {stride: 30}
