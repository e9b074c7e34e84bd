# Fig. 9: harvest vs the SE threshold, every scheme on the same 106 slots per point (5 flights: seed 0 = the scenario's
# starts, 1..4 random boundary entries; every 30th slot), warm-started slot to slot.
kind: slot-sweep
seeds: {start: 0, count: 5}
schemes: [exact, paper, fairness, mrt, random-ps]
grid:
  link.se_threshold_bps_hz: [0.25, 0.375, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0]
options: {stride: 30}
