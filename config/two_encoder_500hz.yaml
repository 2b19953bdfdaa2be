# config/two_encoder.yaml at 500 Hz, design E redesigned for the rate by the rule of benchmarks/rate_redesign.py
# (`python benchmarks/rate_redesign.py --rate 500`: the same search, objective and constraints at every rate; at
# 1 kHz it gives design E of config/default.yaml). design_a is design A, unchanged.
extends: two_encoder.yaml
name: two_encoder_500hz
rate_hz: 500
controllers:
  design_e:
    k: [58.704, 167.657, 304.247, 98.227]
    kappa: 0.005116
    filter: {wn: 1000.8}
    torque_lowpass: 129.8       # rad/s
    observer:
      design: {pattern: butterworth, radius: 362.5}
  # the robust designs redesigned for 500 Hz by the same rule and margins (benchmarks/rate_redesign.py --rate 500
  # --margins --wide --k-range 0.03 6, CMA-ES from the 1 kHz designs; docs/design.md "Margins"). robust_dual: the
# best design of the search with TV <= 2.5 N m/s (the rule allows design A's 3.31 at 500 Hz: 3.04 mrad at 3.18)
  robust_link:
    k: [13.66, 241.575, 23.02, 162.65]
    kappa: 0.1144
    filter: {wn: 400.8}
    torque_lowpass: 68.3        # rad/s
    observer:
      design: {pattern: butterworth, radius: 508.1}
  robust_dual:
    k: [23.596, 243.887, 10.652, 372.001]
    kappa: 0.09389
    filter: {wn: 543.6}
    torque_lowpass: 45.0        # rad/s
    observer:
      design: {pattern: butterworth, radius: 715.7}
