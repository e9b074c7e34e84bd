# Smoke campaign, slot-sweep half (see smoke.yaml): 2 flights x 2 schemes x 2 SE thresholds,
# 4 slots each.
kind: slot-sweep
seeds: [0, 1]
schemes: [exact, mrt]
grid:
  link.se_threshold_bps_hz: [0.5, 2.0]
options: {stride: 150, max_slots: 4}
