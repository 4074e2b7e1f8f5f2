"""Global orders of accuracy from dt sweeps on smooth problems with known solutions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import EXPLICIT_ORDERS

import sim

# dt sweeps (four halvings) in each method's asymptotic range: small enough that the leading
# error term dominates (w dt <= 0.2 for the spring, w = 10), large enough that the error stays
# far above round-off (rk4's smallest error here is ~1e-8)
SWEEPS: dict[str, list[float]] = {
    "euler": [1e-3 / 2**k for k in range(4)],
    "symplectic_euler": [1e-3 / 2**k for k in range(4)],
    "midpoint": [4e-3 / 2**k for k in range(4)],
    "rk4": [2e-2 / 2**k for k in range(4)],
    "verlet": [4e-3 / 2**k for k in range(4)],
}

KS, KD = 100.0, 0.5
W = math.sqrt(KS)


def spring_error(method: str, dt: float, T: float = 1.0) -> float:
    """Phase-space error at T of a unit mass on a damped spring (ks=100, kd=0.5, rest 1) to a
    pinned anchor, started stretched by 0.5, against the closed form."""
    ps = sim.ParticleSystem([[0.0, 0.0], [1.5, 0.0]], m=[np.inf, 1.0])
    ps.add(sim.DampedSprings([[1, 0]], ks=KS, kd=KD, rest=1.0))
    ps.run(T, dt, method)
    gam = KD / 2.0
    wd = math.sqrt(KS - gam**2)
    a, b = 0.5, gam * 0.5 / wd
    e = math.exp(-gam * T)
    u = e * (a * math.cos(wd * T) + b * math.sin(wd * T))
    du = e * ((wd * b - gam * a) * math.cos(wd * T) - (gam * b + wd * a) * math.sin(wd * T))
    return math.hypot(ps.x[1, 0] - 1.0 - u, (ps.v[1, 0] - du) / W)


def cyclotron_error(method: str, dt: float, T: float = 1.0) -> float:
    """Position error at T of a unit charge in B = 4 (2-D) against the exact circle."""
    ps = sim.ParticleSystem([[0.0, 0.0]], [[1.0, 0.0]]).add(sim.MagneticField(4.0, 1.0))
    ps.run(T, dt, method)
    w, r = 4.0, 0.25
    exact = np.array([r * math.sin(w * T), -r * (1.0 - math.cos(w * T))])
    return float(np.linalg.norm(ps.x[0] - exact))


def fitted_order(errors: list[float], dts: list[float]) -> float:
    """Slope of log(error) against log(dt), least squares."""
    return float(np.polyfit(np.log(dts), np.log(errors), 1)[0])


@pytest.mark.parametrize("method", sorted(EXPLICIT_ORDERS))
def test_order_damped_spring(method: str) -> None:
    dts = SWEEPS[method]
    errors = [spring_error(method, dt) for dt in dts]
    assert all(np.isfinite(errors)) and min(errors) > 0
    # the fitted slope of a clean asymptotic sweep is within a few hundredths of the order;
    # 0.3 leaves room for the next error term while telling every order from its neighbours
    assert fitted_order(errors, dts) == pytest.approx(EXPLICIT_ORDERS[method], abs=0.3)


@pytest.mark.parametrize("method", sorted(EXPLICIT_ORDERS))
def test_order_cyclotron(method: str) -> None:
    # velocity-dependent force: the symplectic methods lose nothing here either
    dts = [d * 0.5 for d in SWEEPS[method]]  # w = 4 but the force is stiffer through v
    errors = [cyclotron_error(method, dt) for dt in dts]
    assert fitted_order(errors, dts) == pytest.approx(EXPLICIT_ORDERS[method], abs=0.3)


def test_orders_are_distinct_and_errors_ranked() -> None:
    """At the same dt higher-order methods are more accurate on the smooth spring."""
    dt = 2e-3
    err = {m: spring_error(m, dt) for m in EXPLICIT_ORDERS}
    assert err["rk4"] < err["midpoint"] < err["euler"]
    assert err["verlet"] < err["symplectic_euler"] < err["euler"]


def test_time_dependent_field_order_rk4() -> None:
    """The integrators pass the stage times to a user field: dv/dt = cos(t) has v = sin(t), and
    an RK4 that evaluated the field at the wrong times would lose its fourth order."""

    def field(t: float, x: np.ndarray, v: np.ndarray, f: np.ndarray) -> None:
        f[0, 0] += math.cos(5.0 * t)

    errors = []
    dts = [0.1, 0.05, 0.025, 0.0125]
    for dt in dts:
        ps = sim.ParticleSystem([[0.0, 0.0]]).add(sim.ForceField(field))
        ps.run(2.0, dt, "rk4")
        errors.append(abs(ps.v[0, 0] - math.sin(10.0) / 5.0)
                      + abs(ps.x[0, 0] - (1.0 - math.cos(10.0)) / 25.0))
    assert fitted_order(errors, dts) == pytest.approx(4.0, abs=0.3)
