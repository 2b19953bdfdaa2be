# config/two_encoder.yaml at 2 kHz, design E redesigned for the rate by the rule of benchmarks/rate_redesign.py
# (`python benchmarks/rate_redesign.py --rate 2000`: the same search, objective and constraints at every rate; at
# 1 kHz it gives design E of config/default.yaml). design_a is design A, unchanged.
extends: two_encoder.yaml
name: two_encoder_2khz
rate_hz: 2000
controllers:
  design_e:
    k: [134.198, 86.554, 165.09, 99.59]
    kappa: 0.01496
    filter: {wn: 649.2}
    torque_lowpass: 122.1       # rad/s
    observer:
      design: {pattern: butterworth, radius: 536.8}
  # the robust designs redesigned for 2 kHz by the same rule and margins (benchmarks/rate_redesign.py --rate 2000
  # --margins --wide --k-range 0.03 6, CMA-ES from the 1 kHz designs; docs/design.md "Margins")
  robust_link:
    k: [32.337, 242.475, 27.79, 181.119]
    kappa: 0.01544
    filter: {wn: 367.9}
    torque_lowpass: 75.1        # rad/s
    observer:
      design: {pattern: butterworth, radius: 629.5}
  robust_dual:
    k: [35.289, 248.21, 28.492, 218.912]
    kappa: 0.01544
    filter: {wn: 404.6}
    torque_lowpass: 65.9        # rad/s
    observer:
      design: {pattern: butterworth, radius: 600.9}
# the watchdogs count periods: 40 at 2 kHz is the 20 ms that 20 are at 1 kHz
emulator: {sync_timeout_periods: 40}
supervision: {max_missed: 40}
