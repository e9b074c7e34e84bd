# Fig. 6: normalised objective along the default flight, every 7th slot (104 slots), warm-started
# slot to slot as the station does.
kind: slot-sweep
seeds: [0]
schemes: [exact, paper, fairness, mrt, random-ps]
options: {stride: 7}
