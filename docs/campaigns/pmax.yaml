# Fig. 7: harvest vs Pmax, every scheme on the same 106 slots per point (5 flights: seed 0 = the scenario's
# starts, 1..4 random boundary entries; every 30th slot), warm-started slot to slot.
kind: slot-sweep
seeds: {start: 0, count: 5}
schemes: [exact, paper, fairness, mrt, random-ps]
grid:
  base_station.pmax_dbm: [25, 30, 35, 40, 45]
options: {stride: 30}
