# config/two_encoder.yaml at 500 Hz, design E redesigned for the rate by the rule of benchmarks/rate_redesign.py
# (`python benchmarks/rate_redesign.py --rate 500`: the same search, objective and constraints at every rate; at
# 1 kHz it returns design E itself). Design E's 1 kHz figures at 500 Hz leave its ~52 rad/s tracking mode unstable
# (check 1.0006): the 2 ms delay and the low-pass's lag take its damping. design_a is design A, unchanged.
extends: two_encoder.yaml
name: two_encoder_500hz
rate_hz: 500
controllers:
  design_e:
    kappa: 0.02085
    filter: {wn: 513.6}
    torque_lowpass: 371.9       # rad/s
    observer:
      design: {pattern: butterworth, radius: 447.7}
