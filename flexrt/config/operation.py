"""How a run is carried out and judged: the run on the bus (``hil:``), what the master watches there
(``supervision:``), real-time scheduling and placement (``realtime:``), and the offline verdicts (``divergence:``,
``metrics:``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class HilConfig:
    """The bench on one machine (``flexrt hil``), and the length of a run on the bus (``flexrt run`` too)."""

    #: which entry of ``controllers`` runs on the bus (null: the first)
    controller: str | None = None
    #: [s] of control after bring-up (``flexrt run`` and ``flexrt hil``; ``--duration`` overrides it)
    duration: float = 20.0
    #: [s] between live status lines of ``flexrt run`` / ``flexrt hil`` (0: none)
    status_period: float = 1.0
    #: wall period = time_scale x period (``emulator.clock: sync`` only: a slow-motion bench)
    time_scale: float = 1.0


@dataclass(frozen=True)
class SupervisionConfig:
    """What the master watches on the bus, on a real drive and on the emulator alike (``flexrt run``, ``flexrt hil``,
    ``flexrt probe``): the sample deadline, the watchdogs and safe stops, the recovery after a gap, the innovation
    gate and the bring-up timeouts."""

    #: the sample's TPDOs are awaited until this fraction of the period (RPDO1 then has the rest)
    deadline_fraction: float = 0.75
    #: [samples] consecutive missed samples before a safe stop
    max_missed: int = 20
    #: [rad] abs(y - x1d) beyond this: safe stop (null: off)
    max_following_error: float | None = 0.5
    #: [N m] the drive's torque actual (0x6077) off the command it follows by more than this ...
    torque_actual_band: float = 0.1
    #: [cycles] ... in this many control cycles in a row: safe stop (another node commanding the drive)
    torque_actual_cycles: int = 3
    #: [N m] after missed samples or skipped periods the command moves at most this per sample, while coasting and
    #: for ``recovery_samples`` samples after the first new measurement (docs/design.md "Recovery")
    recovery_step: float = 0.01
    #: [samples] how long after the first new measurement the command stays bounded by ``recovery_step``
    recovery_samples: int = 20
    #: [samples] shorter gaps are not bounded after when their next sample is within ``innovation_gate`` of the
    #: prediction (their kick is within the law's own steps)
    recovery_gap: int = 8
    #: [rad] a sample whose link angle is off the observer's prediction by more than innovation_gate +
    #: innovation_growth x n^2 (n: samples coasted before it) is not used: coasted, counted as missed
    innovation_gate: float = 0.02
    #: [rad] the gate's growth per coasted sample squared (see ``innovation_gate``)
    innovation_growth: float = 1e-4
    #: [s] a SYNC sent later than this after its deadline: its sample is not used
    max_sync_lateness: float = 0.0002
    #: [samples] the same link count this many samples in a row while the observer has the arm moving ...
    frozen_samples: int = 5
    #: [rad/s] ... faster than this: a frozen encoder, safe stop
    frozen_speed: float = 0.5
    #: [rad] soft limits (low, high) on the link angle: leaving them is a safe stop (null: none)
    position_limits: tuple[float, float] | None = None
    #: [s] the answer to one SDO request (bring-up, probe, release)
    sdo_timeout: float = 0.5
    #: [s] the drive's boot-up message after NMT reset communication
    bootup_timeout: float = 3.0


@dataclass(frozen=True)
class RealtimeConfig:
    """Real-time scheduling, CPU placement and PM QoS of the controller (``flexrt run``, ``flexrt hil``) and of the
    bench's other processes (``flexrt hil``). The controller runs at SCHED_FIFO 80; a priority of 0 is the normal
    scheduler. Nothing here applies unless ``enabled`` is true."""

    #: SCHED_FIFO, CPU pinning and PM QoS when permitted (false: the normal scheduler, nothing pinned)
    enabled: bool = True
    #: pin the control loop to this CPU (null: any)
    cpu: int | None = None
    #: pin the embedded python-can-remote server to this CPU (``flexrt hil``, loopback bus only; null: any)
    bus_cpu: int | None = None
    #: SCHED_FIFO priority of the embedded bus server (0: normal scheduler)
    bus_priority: int = 70
    #: pin the emulated drive process to this CPU (``flexrt hil``; null: any)
    emulator_cpu: int | None = None
    #: SCHED_FIFO priority of the emulated drive process (0: normal scheduler)
    emulator_priority: int = 60
    #: [us] a system-wide PM QoS request held by the controller while it runs (/dev/cpu_dma_latency, as cyclictest
    #: does); 0 keeps every idle CPU polling rather than halting; null: no request
    cpu_latency_us: int | None = None
    #: only these CPUs idle by polling during the bench (``flexrt hil``; real speed only: not with time_scale > 1)
    poll_cpus: tuple[int, ...] = ()


@dataclass(frozen=True)
class DivergenceConfig:
    """When an offline run counts as diverged (it stops there, ``diverged_at`` in its metrics)."""

    max_angle: float = 100.0  #: [rad] abs(q1) or abs(q2) beyond this: diverged
    max_rate: float = 1.0e4  #: [rad/s] abs(dq1) or abs(dq2) beyond this: diverged
    max_torque: float = 1.0e6  #: [N m] the control law's output before the torque limit beyond this: diverged


@dataclass(frozen=True)
class MetricsConfig:
    """The window the tracking and torque metrics (``metrics.json``) are computed over."""

    window: tuple[float, float] = (2.0, 10.0)  #: [s] metrics over t in [start, end]
