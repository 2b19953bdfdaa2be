"""The drive's sensing and actuation model: encoder counts and per-mille torque <-> SI values.

One model for the offline simulation (what the controller sees of the true plant), the control step (the torque
a command becomes) and the emulated drive (its encoders and torque stage). Integers appear only as the raw
values of the drive's objects (0x60E4, 0x6064 counts; 0x6071 / 0x6077 per-mille of 0x6076).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from flexrt.ops import SCALAR, Ops

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Scaling:
    """Drive unit conversions.

    counts_per_rev_link / counts_per_rev_motor: encoder resolution [counts/rev].
    rated_torque_mNm: 0x6076 [mN m]; one torque LSB is rated/1000.
    max_torque_permille: 0x6072, the clamp on the target torque [per-mille of rated].
    """

    counts_per_rev_link: int = 2**17
    counts_per_rev_motor: int = 2**17
    rated_torque_mNm: int = 1000
    max_torque_permille: int = 1000

    @property
    def rated_torque(self) -> float:
        """Rated torque [N m]."""
        return self.rated_torque_mNm / 1000.0

    @property
    def max_torque(self) -> float:
        """Largest torque the drive applies [N m]."""
        return self.max_torque_permille * self.rated_torque / 1000.0

    # Encoders: floor quantisation, as an incremental count does; count 0 at angle 0, no wrap-around.
    def link_counts(self, q: Any, ops: Ops = SCALAR) -> Any:
        """Link encoder count (0x60E4) at angle q [rad]: an int (scalar) or an integer-valued float array."""
        return ops.floor(q * (self.counts_per_rev_link / TWO_PI))

    def link_rad(self, counts: Any) -> Any:
        return counts * (TWO_PI / self.counts_per_rev_link)

    def motor_counts(self, q: Any, ops: Ops = SCALAR) -> Any:
        return ops.floor(q * (self.counts_per_rev_motor / TWO_PI))

    def motor_rad(self, counts: Any) -> Any:
        return counts * (TWO_PI / self.counts_per_rev_motor)

    def quantise_motor(self, q: Any, ops: Ops = SCALAR) -> Any:
        """What the controller sees of a true motor angle q [rad] (0x6064)."""
        return self.motor_rad(self.motor_counts(q, ops))

    def quantise_link(self, q: Any, ops: Ops = SCALAR) -> Any:
        """What the controller sees of a true link angle q [rad]."""
        return self.link_rad(self.link_counts(q, ops))

    # Torque: int16 per-mille of rated, clamped to 0x6072.
    def torque_raw(self, tau: Any, ops: Ops = SCALAR) -> Any:
        """Target torque (0x6071) [per-mille of rated] for tau [N m]: rounded half to even and clamped to
        +/-0x6072, as an integer-valued float."""
        lim = self.max_torque_permille
        return ops.clip(ops.rint(tau * (1000.0 / self.rated_torque)), -lim, lim)

    def torque_si(self, raw: Any) -> Any:
        return raw * (self.rated_torque / 1000.0)

    def quantise_torque(self, tau: Any, ops: Ops = SCALAR) -> Any:
        """The torque a drive applies for a commanded tau [N m]."""
        return self.torque_si(self.torque_raw(tau, ops))
