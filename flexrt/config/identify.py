"""The ``identify:`` section: how ``flexrt identify`` excites the arm and what it may do while it does.

The excitation is a bounded torque (multisine or PRBS) added to a gentle hold of the link at ``operating_point``
(PD on the link angle plus the nominal model's gravity torque there), inside ``link_limits``. Ranges are in
:mod:`flexrt.config.bounds`; what ties fields together (limits around the operating point, the band below
Nyquist) in :mod:`flexrt.config.checks`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class IdentifyConfig:
    """``flexrt identify``: the excitation, the hold around the operating point and the guard."""

    excitation: Literal["multisine", "prbs"] = "multisine"  #: the excitation torque's signal: multisine or PRBS
    amplitude: float = 0.3  #: [N m] peak of the excitation torque (the hold's torque comes on top)
    band: tuple[float, float] = (0.5, 12.0)  #: [Hz] multisine lines / PRBS clock band
    duration: float = 24.0  #: [s] of excitation (after the ramp-in and the settling), at most 30 s at 1 kHz
    settle: float = 1.0  #: [s] held still at the operating point before the excitation (ramped in over 0.5 s)
    operating_point: float = 0.0  #: [rad] link angle held during the excitation
    link_limits: tuple[float, float] = (-0.45, 0.45)  #: [rad] the link's range: the guard stops the excitation before
    guard_margin: float = 0.05  #: [rad] ... within this of a limit (torque ramped out, then the run stops)
    hold_stiffness: float = 1.5  #: [N m/rad] PD hold on the link angle (keeps the slow rigid-body mode in range)
    hold_damping: float = 0.05  #: [N m s/rad] on the link rate low-passed at 60 rad/s
    seed: int = 1  #: random phases (multisine) or sequence (PRBS)
    holdout: float = 0.25  #: the last fraction of the excitation, kept out of the fit for validation
