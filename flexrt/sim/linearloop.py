"""The sampled closed loop, linearised, assembled from its two halves so that the true plant can be changed
without linearising the controller again: the basis of the margins (:mod:`flexrt.sim.margins`).

- The controller: the one-period map of the :class:`~flexrt.control.runtime.ControlStep` from its state s and the
  sample's angles y = (link q1, motor q2) to its next state and the command u, linearised by central differences
  about the origin (the very step :mod:`flexrt.sim.stability` linearises: friction out, switching off, no
  quantisation), once per controller.
- The plant: dx/dt = A x + B tau of the true plant (:class:`~flexrt.model.plant.Plant`, its modes included,
  friction out), linearised about the origin, and held exactly over each piece of a period (:func:`zoh`).
- Between them the torque gain g and the true transport delay d = n + f periods: the command v_k = g u_k enters a
  line of the n + 1 commands before it, and over period k the plant receives v_{k-n-1} for f T and v_{k-n} for
  the rest (:mod:`flexrt.model.delay`).

The state is (plant x, the line's commands, controller s). The loop matrix is affine in g (the gain only scales
the command entering the line), which the gain margin uses. With g = 1 and the designed delay the matrix has the
eigenvalues of :func:`flexrt.sim.stability.closed_loop_matrix`'s, plus a zero for the line's copy of the last
command (tests/sim/test_margins.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from flexrt.config import RunConfig
from flexrt.control.linear import zoh
from flexrt.model import delay as transport
from flexrt.model.build import mode
from flexrt.model.plant import Plant, PlantParams
from flexrt.ops import SCALAR

H = 1e-7  # central-difference step (the stability check's)


@dataclass(frozen=True)
class Controller:
    """The controller's linearised period: [s'; u] = G [s; y1; y2] (s: ``n`` states, y: link and motor angle)."""

    G: np.ndarray  # (n + 1, n + 2)
    n: int
    motor: bool  # it reads the motor encoder (else its column of y2 is zero)


@dataclass(frozen=True)
class PlantModel:
    """The true plant linearised at the origin: dx/dt = A x + B tau; the encoders read x[0] (link) and x[2] (motor)."""

    A: np.ndarray
    B: np.ndarray  # (nx, 1)


def linear_controller(cfg: RunConfig, name: str) -> Controller:
    """The controller's linearised period, at a sample far past start-up (:data:`flexrt.sim.stability.K_FAR`)."""
    from flexrt.sim.stability import K_FAR, linearised_step  # stability imports this module's users

    _, step = linearised_step(cfg, name, SCALAR)
    n = len(step.state_vector())

    def period(w: np.ndarray) -> np.ndarray:
        step.load_state_vector([float(v) for v in w[:n]])
        y1, y2 = float(w[n]), float(w[n + 1])
        u = step(K_FAR, y1, motor=y2) if step.uses_motor else step(K_FAR, y1)
        return np.array([*step.state_vector(), u], dtype=float)

    return Controller(_jacobian(period, n + 2), n, step.uses_motor)


def _jacobian(fn: Any, n: int) -> np.ndarray:
    cols = []
    for i in range(n):
        dz = np.zeros(n)
        dz[i] = H
        cols.append((fn(dz) - fn(-dz)) / (2 * H))
    return np.array(cols).T


def linear_plant(cfg: RunConfig, true: PlantParams, drive_train: Any = "config") -> PlantModel:
    """The true plant ``true`` (I, J, K, MgL; friction removed) with the config's modes, or with ``drive_train``
    (a :class:`~flexrt.model.plant.Mode` or None) in place of the config's, linearised about the origin; the
    torque gain is the loop's (:meth:`LinearLoop.matrix`), not the plant's."""
    train = mode(cfg, "drive_train") if drive_train == "config" else drive_train
    plant = Plant(replace(true, a1=0.0, a2=0.0), cfg.period, None, drive_train=train,
                  link_mode=mode(cfg, "link_mode"))
    nx = plant.n_states

    def f(w: np.ndarray) -> np.ndarray:
        return np.array(plant.derivative(tuple(float(v) for v in w[:nx]), 0.0, float(w[nx])), dtype=float)

    AB = _jacobian(f, nx + 1)
    return PlantModel(AB[:, :nx], AB[:, nx:])


@dataclass
class LinearLoop:
    """One controller on one linearised true plant at sample period ``T`` [s]."""

    ctrl: Controller
    plant: PlantModel
    T: float
    _held: dict[float, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)

    def held(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi, Gam) of the plant over ``tau`` [s] with its torque held (:func:`zoh`), remembered."""
        out = self._held.get(tau)
        if out is None:
            out = self._held[tau] = zoh(self.plant.A, self.plant.B, tau)
        return out

    def matrix(self, gain: float = 1.0, delay: float = 1.0) -> np.ndarray:
        """The one-period loop matrix with torque gain ``gain`` and true delay ``delay`` [periods, >= 0]."""
        T = self.T
        nx, ns = self.plant.A.shape[0], self.ctrl.n
        n, f = transport.split(delay)
        nh = n + 1
        N = nx + nh + ns
        X, Hs, S = slice(0, nx), slice(nx, nx + nh), slice(nx + nh, N)
        Y = np.zeros((2, N))
        Y[0, 0] = 1.0
        if self.ctrl.motor:
            Y[1, 2] = 1.0
        G = self.ctrl.G
        sel_s = np.zeros((ns, N))
        sel_s[:, S] = np.eye(ns)
        su = G[:, :ns] @ sel_s + G[:, ns:] @ Y  # rows: s' (ns), then u
        full = np.zeros((nh + 1, N))  # v_{k-n-1} .. v_{k-1}, then v_k = g u_k
        full[:nh, Hs] = np.eye(nh)
        full[nh] = gain * su[ns]
        M = np.zeros((N, N))
        Phi, Gam = self.held(T)
        M[X, X] = Phi
        if f == 0.0:
            M[X] += Gam @ full[1:2]
        else:
            Phi2, Gam2 = self.held((1.0 - f) * T)
            _, Gam1 = self.held(f * T)
            M[X] += Phi2 @ Gam1 @ full[0:1] + Gam2 @ full[1:2]
        M[Hs] = full[1:]
        M[S] = su[:ns]
        return M


def linear_loop(cfg: RunConfig, name: str, true: PlantParams, ctrl: Controller | None = None,
                drive_train: Any = "config") -> LinearLoop:
    """The loop of controller ``name`` on the true plant ``true`` (``ctrl``: its :func:`linear_controller`, when
    the caller has it)."""
    return LinearLoop(ctrl or linear_controller(cfg, name), linear_plant(cfg, true, drive_train), cfg.period)
