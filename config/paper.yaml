# The paper's section 2, exactly as printed (Yang et al. 2018): its ILO gains, its command-filtered
# backstepping (eq. 20-29, consistent filter form), the friction left in the observer's disturbance and
# compensated in eq. 29, tau_d = 10 sin t N m, the 15 % corner. Torque applied at once, ideal sensing (the
# paper's continuous-time setting, sampled at 1 kHz). It diverges: see docs/design.md and `flexrt check`.
name: paper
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
  perturbation: {I: 0.15, J: -0.15, K: -0.15, MgL: 0.15}
  substeps: 20
reference: {kind: sine, amplitude: 6.283185307179586, omega: 1.0}
disturbance: {kind: sine, amplitude: 10.0, omega: 1.0}
drive:
  rated_torque_mNm: 1000
  max_torque_permille: 32767    # no practical torque limit (the paper has none)
sensing: {delay_periods: 0, quantise_link: false, quantise_torque: false}
controllers:
  paper_cfb:
    kind: cfb_paper
    k: [53.1, 42.4, 51.7, 67.7]
    filter: {wn: 600.0, zeta: 0.9, initialise: true}
    observer:
      friction_in_model: false
      delay_aware: false
      gains:
        L: [0.81, 983.0, 12.36, 1079.0]
        mu1: [0.45, 0.42, 0.38, 0.39]     # diag
        mu2: [0.12, 41.0, 0.39, 293.0]
  paper_smc:
    kind: smc_backstepping
    k: [53.1, 42.4, 51.7, 67.7]
    observer:
      friction_in_model: false
      delay_aware: false
      gains:
        L: [0.81, 983.0, 12.36, 1079.0]
        mu1: [0.45, 0.42, 0.38, 0.39]
        mu2: [0.12, 41.0, 0.39, 293.0]
metrics: {window: [2.0, 10.0]}
