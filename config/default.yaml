# flexrt reference run: the working design ("design A", docs/design.md) beside the sliding-mode baseline.
# 1 kHz, one period of transport delay (CANopen SYNC timing), 2^17 counts/rev link encoder, int16 per-mille
# torque of a 1 N m rated drive, the "P15" true plant (I +15 %, J -15 %, K -15 %, MgL +15 %), tau_d = 0.1 sin t.
name: default
rate_hz: 1000
duration: 10.0

plant:
  # nominal model (what observer and controllers know), SI units
  I: 1.35e-4
  J: 2.16e-3
  K: 7.47
  M: 0.2
  L: 0.02
  g: 9.8
  a1: 0.0163
  a2: 0.00811
  c1: 15.0
  c2: 15.0     # missing in the paper; the Stribeck hump needs c2 > c3
  c3: 1.5
  perturbation: {I: 0.15, J: -0.15, K: -0.15, MgL: 0.15}   # the true plant
  substeps: 10        # RK4 steps per control period (100 us)
  initial_state: [0.0, 0.0, 0.0, 0.0]

reference: {kind: sine, amplitude: 6.283185307179586, omega: 1.0}   # x1d = 2 pi sin t
disturbance: {kind: sine, amplitude: 0.1, omega: 1.0}               # tau_d = 0.1 sin t [N m]

drive:
  node_id: 1
  link_counts_per_rev: 131072
  motor_counts_per_rev: 131072
  rated_torque_mNm: 1000        # 0x6076: one torque LSB = 1 mN m
  max_torque_permille: 1000     # 0x6072: above the 0.81 N m start-up peak
  heartbeat_ms: 100
  heartbeat_timeout_ms: 300
  # one 8-byte TPDO1 (statusword, link position, torque actual) instead of TPDO1-3: a third less bus time per
  # cycle and two frames fewer through the loopback bus's hops (flexrt/master/pdomap.py, docs/design.md)
  pdo_layout: compact

emulator:                       # the emulated drive only (flexrt hil, flexrt-emulator)
  clock: wall                   # the plant follows the drive's clock; sync: whole periods of the SYNC grid
  sync_timeout_periods: 20      # no SYNC / RPDO for 20 periods while enabled: EMCY 0x8250, quick stop

# timestamps: none | sync_send | sync_echo | drive: the observer uses each sample's real instant (README
# "Time-stamped samples"; on the bench sync_echo brings the estimates and the torque TV back to ~1.1x offline,
# against ~8x with none; not used against the emulator's sync clock, which latches on the k T grid);
# latch_jitter: {kind: normal, mean_us: 16, std_us: 25} plays the bench's jitter in flexrt sim
sensing: {delay_periods: 1, quantise_link: true, quantise_torque: true, timestamps: sync_echo}

controllers:
  design_a:
    kind: cfb_delta
    k: [53.1, 42.4, 51.7, 67.7]
    kappa: 0.01
    filter: {wn: 800.0, zeta: 0.9, initialise: true}
    predictor: true
    torque_lowpass: 1000.0      # rad/s
    observer:
      friction_in_model: true
      delay_aware: true
      design: {channel: 4, pattern: butterworth, radius: 400.0}
  # design E (docs/design.md "Two encoders"): both encoders in the observer (link 0x60E4 and motor 0x6064: the bench
  # needs drive.pdo_layout compact_dual or standard, config/two_encoder.yaml), 6 Butterworth poles of radius
  # 514.6 rad/s, the law's k, kappa, wn and the torque low-pass found by the per-rate rule of
  # benchmarks/rate_redesign.py (--rate 1000; the 500 Hz and 2 kHz designs: config/two_encoder_*.yaml)
  design_e:
    kind: cfb_delta
    k: [98.347, 95.925, 164.94, 142.851]
    kappa: 0.009115
    filter: {wn: 754.7, zeta: 0.9, initialise: true}
    predictor: true
    torque_lowpass: 120.7       # rad/s
    observer:
      friction_in_model: true
      delay_aware: true
      measure: [link, motor]
      design: {pattern: butterworth, radius: 514.6}
  # robust_link: link encoder only, the bench's controller (hil.controller). Design A's structure, every
  # figure found by the per-rate rule under the margins below (docs/design.md "Margins"; `python
  # benchmarks/rate_redesign.py --rate 1000 --base design_a --margins --wide --k-range 0.03 6`, TPE then
  # --sampler cmaes from its best): stable for a torque gain of 0.5-2 (nominal) and 0.7-1.4 (every +/-15 % corner),
  # for a true delay up to 3 periods, every mode at zeta >= 0.1, every +/-30 % corner stable and a drive-train
  # mode at 3x the joint's frequency; `flexrt check` fails it if it ever misses one (require_margins)
  robust_link:
    kind: cfb_delta
    k: [17.99, 218.101, 19.281, 166.131]
    kappa: 0.132
    filter: {wn: 380.7, zeta: 0.9, initialise: true}
    predictor: true
    torque_lowpass: 95.7        # rad/s
    require_margins: true
    observer:
      friction_in_model: true
      delay_aware: true
      design: {channel: 4, pattern: butterworth, radius: 643.1}
  # robust_dual: the same rule and margins with both encoders in the observer (design E's structure; the bench needs
  # drive.pdo_layout compact_dual, as config/two_encoder.yaml has it); CMA-ES from robust_link's figures
  robust_dual:
    kind: cfb_delta
    k: [31.391, 253.518, 19.076, 404.958]
    kappa: 0.09178
    filter: {wn: 461.5, zeta: 0.9, initialise: true}
    predictor: true
    torque_lowpass: 46.2        # rad/s
    require_margins: true
    observer:
      friction_in_model: true
      delay_aware: true
      measure: [link, motor]
      design: {pattern: butterworth, radius: 639.2}
  smc:
    kind: smc_backstepping
    k: [53.1, 42.4, 51.7, 67.7]
    boundary_layer: null        # sign switching; eta = 1.2 max|tau_d| + 0.05 N m
    observer:
      friction_in_model: true
      delay_aware: true
      design: {channel: 4, pattern: butterworth, radius: 400.0}

# flexrt identify (flexrt/config/identify.py): a multisine torque of 0.3 N m peak, 0.5-12 Hz, for 24 s at 1 kHz on
# top of a gentle PD hold of the link at 0 rad (its rate low-passed: the joint's resonance is non-collocated); the
# guard ramps the excitation out 0.05 rad before the limits; the last quarter is held out for validation
identify: {excitation: multisine, amplitude: 0.3, band: [0.5, 12.0], duration: 24.0, settle: 1.0,
           operating_point: 0.0, link_limits: [-0.45, 0.45], guard_margin: 0.05, hold_stiffness: 1.5,
           hold_damping: 0.05, seed: 1, holdout: 0.25}

# the robustness a design is held to (docs/design.md "Margins"), each checked at the nominal plant and every
# +/-`spread` corner: flexrt tune's and benchmarks/rate_redesign.py --margins' constraints, and what flexrt check
# asks of a controller with require_margins: true. null turns one off.
margins:
  spread: 0.15
  gain_nominal: [0.5, 2.0]      # R1: stable for every torque gain in this range at nominal ...
  gain_corners: [0.7, 1.4]      # ... and in this one at every corner
  delay_periods: 3.0            # R2: stable for every true delay up to this [periods]
  min_damping: 0.1              # R3: every closed-loop mode at least this damping ratio
  wide_spread: 0.30             # R4: stable at every corner of this wider spread
  drive_train: {frequency_ratio: 3.0, damping: 0.02, inertia_fraction: 0.5}   # R5: with this motor-side mode

metrics: {window: [2.0, 10.0]}
bus: {interface: auto}
# deadline 0.75 T: the sample's TPDOs are awaited until then, and the RPDO still leaves a quarter period before the
# next SYNC (SYNC -> TPDO on a bus: benchmarks/hop_latency.py RUN; docs/design.md, "On the bus").
# Placement: bus server + emulator on CPU 0 (server above the drive), the loop alone on CPU 1.
# poll_cpus: CPU 0, which carries every frame hop, idles by polling during the bench (a halted vCPU's wake-up is a
# hypervisor round trip); CPU 1 keeps halting, because two never-idle vCPUs draw the host's throttling.
hil: {controller: robust_link, duration: 20.0}
supervision: {deadline_fraction: 0.75, max_missed: 20}
realtime: {enabled: true, cpu: 1, bus_cpu: 0, bus_priority: 70, emulator_cpu: 0, emulator_priority: 60, poll_cpus: [0]}
