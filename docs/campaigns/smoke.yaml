# Smoke campaign: a few seeds of track (under a minute here with the slot sweep beside it):
#   lawn-swipt campaign run docs/campaigns/smoke.yaml --out /tmp/smoke
#   lawn-swipt campaign run docs/campaigns/smoke-sweep.yaml --out /tmp/smoke-sweep
#   lawn-swipt campaign collect /tmp/smoke && lawn-swipt campaign plot /tmp/smoke --out /tmp/smoke/figures
# (a spec holds one job kind, so the slot sweep half is smoke-sweep.yaml)
kind: track
seeds: [0, 1]
controllers: [mpc-N10, pid]
