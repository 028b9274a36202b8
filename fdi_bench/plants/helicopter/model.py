"""The 3-DoF helicopter: parameters (Table 2), nonlinear model (1a)-(1c), linearization (6)-(12).

Angles are deviations in radians: elevation ``eps``, pitch ``rho``, travel ``theta``; the
state is ``x = [eps, rho, theta, eps_dot, rho_dot, theta_dot]``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

__all__ = [
    "PlantParams",
    "WORKSPACE",
    "accelerations",
    "dynamics",
    "equilibrium_voltage",
    "equilibrium_input",
    "linearize",
    "elevation_subsystem",
    "pitch_travel_subsystem",
]

# Table 1: |eps| <= 25 deg, |rho| <= 90 deg; travel is unbounded.
WORKSPACE = {"eps": math.radians(25.0), "rho": math.radians(90.0)}


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the helicopter, Table 2 defaults (SI units)."""

    J_eps: float = 0.91  # kg m^2, elevation inertia
    J_rho: float = 0.0364  # kg m^2, pitch inertia
    J_theta: float = 0.91  # kg m^2, travel inertia
    K_p: float = 0.686  # N, flight constant (listed in Table 2, unused by (1))
    K_f: float = 0.1188  # N/V, force-voltage constant of the propellers
    M_h: float = 1.15  # kg, helicopter body
    M_w: float = 1.87  # kg, counterweight
    L_a: float = 0.66  # m, travel axis to body
    L_h: float = 0.177  # m, pitch axis to each motor
    L_w: float = 0.47  # m, travel axis to counterweight
    g: float = 9.81  # m/s^2

    @property
    def tau_g(self) -> float:
        """Gravitational torque about the elevation axis, tau_g = g (M_w L_w - M_h L_a)."""
        return self.g * (self.M_w * self.L_w - self.M_h * self.L_a)

    def replace(self, **changes: float) -> PlantParams:
        """Return a copy with some parameters changed."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def as_array(self) -> np.ndarray:
        """Parameters packed for the kernels: J_eps, J_rho, J_theta, K_f, L_a, L_h, tau_g."""
        return np.array(
            [self.J_eps, self.J_rho, self.J_theta, self.K_f, self.L_a, self.L_h, self.tau_g],
            dtype=np.float64,
        )

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


def equilibrium_voltage(params: PlantParams | None = None, eps_bar: float = 0.0) -> float:
    """Motor voltage at the operating point, V_eq = -tau_g cos(eps_bar) / (2 K_f L_a)  (32)."""
    p = params or PlantParams()
    return -p.tau_g * math.cos(eps_bar) / (2.0 * p.K_f * p.L_a)


def equilibrium_input(params: PlantParams | None = None, eps_bar: float = 0.0) -> float:
    """Sum input at the operating point, u_seq = V_f + V_b = 2 V_eq (5), (32)."""
    return 2.0 * equilibrium_voltage(params, eps_bar)


def accelerations(eps, rho, F_f, F_b, J_eps, J_rho, J_theta, L_a, L_h, tau_g):
    """(1a)-(1c), written once: the angular accelerations (eps, rho, theta) for the
    propeller thrusts F_f, F_b in newtons, on plain floats. :func:`dynamics` calls it as
    it is; the simulator's integrators (``closed_loop`` beside it) call it compiled
    (``njit(inline="always")`` there, so this module, which the report imports through
    the plant, needs no numba; the word njit here also puts this file in the kernels'
    cache fingerprint, ``resources.kernel_fingerprint``)."""
    F_sum = F_f + F_b
    return (
        (L_a * math.cos(rho) * F_sum + tau_g * math.cos(eps)) / J_eps,  # (1a)
        L_h * (F_f - F_b) / J_rho,  # (1b)
        -L_a * math.sin(rho) * F_sum / J_theta,  # (1c)
    )


def dynamics(x: np.ndarray, F_f: float, F_b: float, params: PlantParams) -> np.ndarray:
    """State derivative of (1a)-(1c) given the propeller thrusts F_f, F_b in newtons.

    With ideal actuators ``F = K_f V``; (20) adds the lag. The same
    :func:`accelerations` as the simulator integrates."""
    p = params
    eps_dd, rho_dd, theta_dd = accelerations(
        float(x[0]), float(x[1]), float(F_f), float(F_b),
        p.J_eps, p.J_rho, p.J_theta, p.L_a, p.L_h, p.tau_g,
    )  # fmt: skip
    return np.array([x[3], x[4], x[5], eps_dd, rho_dd, theta_dd])


def linearize(params: PlantParams | None = None, eps_bar: float = 0.0):
    """Linearization (6)-(7) about X = [eps_bar, 0, 0, 0, 0, 0], U = [u_seq, 0].

    Returns a python-control ``StateSpace`` with inputs ``u = [u_s, u_d]`` (5) and outputs
    the three angles.
    """
    import control

    p = params or PlantParams()
    A = np.zeros((6, 6))
    A[0, 3] = A[1, 4] = A[2, 5] = 1.0
    A[3, 0] = -p.tau_g * math.sin(eps_bar) / p.J_eps
    A[5, 1] = p.tau_g * math.cos(eps_bar) / p.J_theta
    B = np.zeros((6, 2))
    B[3, 0] = p.K_f * p.L_a / p.J_eps
    B[4, 1] = p.K_f * p.L_h / p.J_rho
    C = np.hstack([np.eye(3), np.zeros((3, 3))])
    return control.ss(
        A,
        B,
        C,
        np.zeros((3, 2)),
        inputs=["u_s", "u_d"],
        outputs=["eps", "rho", "theta"],
        states=["eps", "rho", "theta", "eps_dot", "rho_dot", "theta_dot"],
        name="helicopter",
    )


def elevation_subsystem(
    params: PlantParams | None = None, eps_bar: float = 0.0, C: np.ndarray | None = None
):
    """Elevation subsystem (8): x1 = [eps, eps_dot], input u_s; ``C`` defaults to [1 0]."""
    import control

    p = params or PlantParams()
    A1 = np.array([[0.0, 1.0], [-p.tau_g * math.sin(eps_bar) / p.J_eps, 0.0]])
    B1 = np.array([[0.0], [p.K_f * p.L_a / p.J_eps]])
    C1 = np.array([[1.0, 0.0]]) if C is None else np.atleast_2d(np.asarray(C, dtype=float))
    return control.ss(A1, B1, C1, np.zeros((C1.shape[0], 1)), name="elevation")


def pitch_travel_subsystem(
    params: PlantParams | None = None, eps_bar: float = 0.0, C: np.ndarray | None = None
):
    """Pitch-travel subsystem (12): x2 = [rho, theta, rho_dot, theta_dot], input u_d."""
    import control

    p = params or PlantParams()
    A2 = np.zeros((4, 4))
    A2[0, 2] = A2[1, 3] = 1.0
    A2[3, 0] = p.tau_g * math.cos(eps_bar) / p.J_theta
    B2 = np.array([[0.0], [0.0], [p.K_f * p.L_h / p.J_rho], [0.0]])
    C2 = (
        np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
        if C is None
        else np.atleast_2d(np.asarray(C, dtype=float))
    )
    return control.ss(A2, B2, C2, np.zeros((C2.shape[0], 1)), name="pitch-travel")
