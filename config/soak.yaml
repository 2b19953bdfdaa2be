# The live soak's bench (python benchmarks/bench_live.py --soak 600 --config config/soak.yaml): the default
# bench, riding out the emulated drive's falls behind on a loaded 2-CPU host rather than stopping on them; what the
# soak measures is the processes' memory and the recording's growth over minutes. Design A: it rides out bursts of
# lost samples that stop robust_link (python benchmarks/gap_scan.py --bursts 0.28 8).
extends: default.yaml
supervision: {max_missed: 200, max_following_error: null}
emulator: {sync_timeout_periods: 200}
drive: {heartbeat_timeout_ms: 1000}
hil: {controller: design_a}
