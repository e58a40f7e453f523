# The L1 law's sampled-data stability region over A_t x control rate on the SIH twin (hop_sih.yaml beside
# this file), next to what `offboard design` predicts for each rate (the report's stability plot).
# A grid of 8 A_t x 4 rates, the L1 law only, 6 s hops: 33 runs.
name: stability_sih
description: L1 law on the SIH twin, A_t x control rate grid against the offboard design prediction
seed: 11
mode: simulate
missions: [hop_sih]
controllers: [l1]
samples: 1
nominal: true
warmup_s: 1.0
parameters:
  A_t: {grid: [-2, -4, -8, -12, -16, -24, -32, -48]}
  rate_hz: {grid: [50, 100, 125, 250]}
