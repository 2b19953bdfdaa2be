# The starting point of `flexrt tune`: one cfb_delta controller carrying the paper's numbers (Yang et al. 2018:
# k1..k4, the command filter at 600 rad/s, its raw ILO gains L / mu1 / mu2, the friction left to the observer's
# disturbance, no delay compensation), on the bench's conditions of config/default.yaml: 1 kHz, one period of
# transport delay (CANopen SYNC timing), quantised link encoder and torque, the P15 true plant. It diverges (see
# `flexrt check` / `flexrt sim` on this file); `flexrt tune config/tune-from-paper.yaml --trials 300 --out DIR`
# searches from it (README, "Tuning"), with design A and the sliding-mode baseline of default.yaml as references.
name: tune-from-paper
rate_hz: 1000
duration: 10.0
plant:
  I: 1.35e-4
  J: 2.16e-3
  K: 7.47
  M: 0.2
  L: 0.02
  g: 9.8
  a1: 0.0163
  a2: 0.00811
  c1: 15.0
  c2: 15.0
  c3: 1.5
  perturbation: {I: 0.15, J: -0.15, K: -0.15, MgL: 0.15}   # the true plant (P15)
  substeps: 10
reference: {kind: sine, amplitude: 6.283185307179586, omega: 1.0}
disturbance: {kind: sine, amplitude: 0.1, omega: 1.0}
drive:
  rated_torque_mNm: 1000
  max_torque_permille: 1000
sensing: {delay_periods: 1, quantise_link: true, quantise_torque: true}
controllers:
  paper_delta:
    kind: cfb_delta
    k: [53.1, 42.4, 51.7, 67.7]
    kappa: 0.01
    filter: {wn: 600.0, zeta: 0.9, initialise: true}
    observer:
      friction_in_model: false
      delay_aware: false
      gains:
        L: [0.81, 983.0, 12.36, 1079.0]
        mu1: [0.45, 0.42, 0.38, 0.39]     # diag
        mu2: [0.12, 41.0, 0.39, 293.0]
metrics: {window: [2.0, 10.0]}
tune:
  controller: paper_delta
  # log-uniform ranges around design A and the paper (k: a decade either side of 53 .. 68)
  k: [[5.0, 500.0], [5.0, 500.0], [5.0, 500.0], [5.0, 500.0]]
  kappa: [1.0e-4, 100.0]
  wn: [100.0, 3000.0]
  torque_lowpass: [100.0, 3000.0]
  observer_radius: [50.0, 2000.0]
  structure: true
  spread: 0.15
  max_radius: 0.995
  sampler: tpe
  seed: 1
  compare: default.yaml
