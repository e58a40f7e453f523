# The smallest campaign (CI and the tests): a 3 s hop on the SIH twin, two random samples and the nominal
# point, the L1 law against PX4's cascaded PID. 6 runs, about 2 s of CPU.
#   offboard campaign missions/campaigns/tiny.yaml --workers 2 --out /tmp/tiny
name: tiny
description: Tiny campaign for CI — SIH hop, 2 samples + nominal, l1 vs pid
seed: 7
mode: simulate              # simulate (in-process, the fast path) | loopback (MAVLink flight vs the emulator)
missions: [hop_sih]         # names in missions/ or paths relative to this file (hop_sih.yaml is beside it)
controllers: [l1, pid]      # l1 | l1-paper | backstepping | pid
samples: 2                  # random draws per grid point
nominal: true               # also fly the nominal point (the criteria's reference)
duration_s: 3.0             # cap on the mission length, s
warmup_s: 1.0               # hover at the first reference point before the mission clock starts, s
parameters:                 # the uncertainty set (docs/campaigns.md lists every parameter)
  mass_ratio: {uniform: [0.8, 1.2]}
  wind_mps: {uniform: [0.0, 3.0]}
  wind_direction_deg: {uniform: [0.0, 360.0]}
  rate_gain_ratio: {uniform: [0.8, 1.2]}
