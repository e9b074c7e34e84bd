# Fig. 4: tracking RMSE CDF over 100 seeds x 3 UAS (300 flights per controller).
# Seed 0 flies the scenario's starts, seeds 1.. random boundary entries and their own wind.
#   lawn-swipt campaign run docs/campaigns/fig4_rmse_cdf.yaml --out campaigns/fig4
#   lawn-swipt campaign collect campaigns/fig4 && lawn-swipt campaign plot campaigns/fig4 --out docs/figures
kind: track
seeds: {start: 0, count: 100}
controllers: [mpc-N10, mpc-N20, lqr, pid]
