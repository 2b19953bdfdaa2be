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
# the watchdogs count periods: 40 at 2 kHz is the 20 ms that 20 are at 1 kHz
emulator: {sync_timeout_periods: 40}
hil: {max_missed: 40}
