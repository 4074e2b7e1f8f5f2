"""A short tour of the simulator: ``python -m sim.demo``.

1. Error against run time: a damped spring to a pinned anchor, every fixed-step method at one dt
   and rk45 at one tolerance, against the closed form.
2. Stiffness: a 32-particle chain with ks = 1e6 hanging under gravity, stepped at dt = 1e-2;
   the explicit methods raise ``DivergenceError``, implicit Euler settles to the static sag.
3. Contact: a ball bouncing with restitution 0.5 reaches k_r^2 of its drop height.
"""

from __future__ import annotations

import math
import time

import numpy as np

import sim
from sim.bench.stability import chain_static_sag, hanging_chain


def damped_spring_table(dt: float = 1e-3, t_end: float = 10.0) -> list[tuple[str, float, float]]:
    """(method, |x error| (m), wall time (s)) for ks = 100, kd = 0.5, m = 1, x0 = 0.1."""
    ks, kd, x0 = 100.0, 0.5, 0.1
    w0, zeta = 10.0, kd / 20.0
    wd = w0 * math.sqrt(1 - zeta ** 2)
    exact = x0 * math.exp(-zeta * w0 * t_end) * (math.cos(wd * t_end)
                                                 + zeta * w0 / wd * math.sin(wd * t_end))
    def build() -> sim.ParticleSystem:
        ps = sim.ParticleSystem([[0.0, 0.0], [1.0 + x0, 0.0]], m=[np.inf, 1.0])
        return ps.add(sim.DampedSprings([(0, 1)], ks=ks, kd=kd, rest=1.0))

    rows = []
    for method in sim.METHODS:
        build().run(dt, dt, method)  # compile outside the timing
        ps = build()
        t0 = time.perf_counter()
        ps.run(t_end, dt, method)
        wall = time.perf_counter() - t0
        rows.append((method, abs(ps.x[1, 0] - 1.0 - exact), wall))
    return rows


def main() -> int:
    print("1. Damped spring to an anchor (ks=100, kd=0.5, m=1), 10 s at dt=1e-3")
    print("   (rk45: rtol 1e-6, atol 1e-9, steps of at most dt)")
    print(f"   {'method':<18}{'|error| (m)':>14}{'wall (ms)':>12}")
    for method, err, wall in damped_spring_table():
        print(f"   {method:<18}{err:>14.2e}{wall * 1e3:>12.2f}")

    print("\n2. 32-particle chain, ks=1e6, hanging from a pinned end, 20 s at dt=1e-2")
    sag = chain_static_sag()
    for method in sim.METHODS:
        ps = hanging_chain()
        try:
            ps.run(20.0, 1e-2, method)
            err = np.max(np.abs(ps.x[:, 1] - sag))
            print(f"   {method:<18} settled, max error vs static sag {err:.2e} m "
                  f"({ps.last_run_stats or 'fixed step'})")
        except sim.DivergenceError as exc:
            print(f"   {method:<18} DivergenceError at t={exc.t:.2f} s "
                  f"(stable_dt estimate {ps.stable_dt(method):.1e} s)")

    print("\n3. Ball dropped from 1 m onto a floor with restitution 0.5")
    ball = sim.ParticleSystem([[0.0, 1.0]])
    ball.add(sim.Gravity([0.0, -9.81]), sim.Plane([0.0, 0.0], [0.0, 1.0], restitution=0.5))
    heights = []
    for _ in range(9000):
        ball.step(1e-4, "verlet")
        heights.append(ball.x[0, 1])
    h = np.array(heights)
    first = int(np.argmax(h == 0.0))
    print(f"   apex after the first bounce {h[first:].max():.4f} m (k_r^2 = 0.25)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
