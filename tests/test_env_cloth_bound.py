"""``particle_env.cloth_bound``: its hand-written cloth kernels compute the simulator's physics,
so their times are honest lower bounds on ClothFold's step."""

import numpy as np
import pytest

from particle_env import cloth as cl
from particle_env import cloth_bound as cb

PINNED = np.array([0, 11])  # two corners, held as a picker holds a particle


def _cloth_in_air(seed: int = 0):
    """The ClothFold cloth 0.5 m above its floor (which then does nothing), crumpled a little
    and moving, two corners pinned; the simulator's system and the hand-written kernels."""
    rng = np.random.default_rng(seed)
    ps = cl.cloth_system()
    x = ps.x + rng.normal(scale=0.002, size=ps.x.shape)
    x[:, 2] += 0.5
    ps.x = x
    ps.v = rng.normal(scale=0.1, size=ps.x.shape)
    hand = cb.HandWritten(cb.Cloth.of(ps))
    ps.set_mass(PINNED, np.inf)
    inv = np.where(np.isinf(ps.m), 0.0, 1.0 / ps.m)
    return ps, hand, inv


def test_cloth_numbers_are_the_scene_s():
    ps = cl.cloth_system()
    c = cb.Cloth.of(ps)
    structural, shear, bend = cl.grid_springs(cl.N_SIDE)
    assert c.ends.shape == (len(structural) + len(shear) + len(bend), 2) == (746, 2)
    np.testing.assert_array_equal(c.ends, np.concatenate([structural, shear, bend]))
    assert set(c.ks) == {cl.STIFFNESS, cl.SHEAR_STIFFNESS, cl.BEND_STIFFNESS}
    np.testing.assert_allclose(c.rest[:len(structural)], cl.SPACING)
    np.testing.assert_array_equal(c.mass, cl.MASS)
    np.testing.assert_array_equal(c.drag, cl.DRAG)
    np.testing.assert_array_equal(c.g, (0.0, 0.0, -cl.GRAVITY))


def test_symplectic_euler_is_the_simulator_s():
    ps, hand, inv = _cloth_in_air()
    x, v = ps.x.copy(), ps.v.copy()
    assert hand.step("symplectic_euler", x, v, inv, 1e-3 / 20, 20) == 0
    ps.step(1e-3, "symplectic_euler", substeps=20)
    np.testing.assert_allclose(x, ps.x, rtol=0, atol=1e-13)
    np.testing.assert_allclose(v, ps.v, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(x[PINNED], ps.x[PINNED])  # held: moved by their velocity only


def test_backward_euler_is_the_simulator_s():
    ps, hand, inv = _cloth_in_air(1)
    x, v = ps.x.copy(), ps.v.copy()
    v_pinned = v[PINNED].copy()
    iterations = hand.step("implicit_euler", x, v, inv, cl.DT / cl.SUBSTEPS, cl.SUBSTEPS, 1e-10)
    ps.step(cl.DT, "implicit_euler", substeps=cl.SUBSTEPS)
    assert iterations > 10 * cl.SUBSTEPS  # the stiff cloth takes CG many iterations
    np.testing.assert_allclose(v, ps.v, rtol=0, atol=1e-10)  # |dv| up to 0.7 m/s
    np.testing.assert_allclose(x, ps.x, rtol=0, atol=1e-11)
    np.testing.assert_array_equal(v[PINNED], v_pinned)


def test_a_looser_cg_tolerance_takes_fewer_iterations_and_errs_more():
    ps, hand, inv = _cloth_in_air(2)
    h = cl.DT / cl.SUBSTEPS
    out = {}
    for rtol in (1e-10, 1e-3):
        x, v = ps.x.copy(), ps.v.copy()
        out[rtol] = hand.step("implicit_euler", x, v, inv, h, 1, rtol), v
    (tight_it, tight_v), (loose_it, loose_v) = out[1e-10], out[1e-3]
    assert loose_it < tight_it / 2
    dv = np.linalg.norm(tight_v - ps.v)
    err = np.linalg.norm(loose_v - tight_v)
    # a relative residual of 1e-3 leaves an error of that order, times the system's condition
    assert 1e-5 * dv < err < 1e-1 * dv


def test_fold_states_pin_what_the_pickers_hold():
    states = cb.fold_states()
    assert 20 <= len(states) <= 100  # the scripted fold takes 34 steps, ending on success
    pinned = [int(np.isinf(m).sum()) for _, m in states]
    assert max(pinned) == 2 and pinned[0] == 0  # both pickers grip during the fold
    for Y, _ in states:
        assert Y.shape == (cl.N_SIDE ** 2, 2, 3) and np.isfinite(Y).all()
    moved = np.abs(states[-1][0][:, 0] - states[0][0][:, 0]).max()
    assert moved > 5 * cl.SPACING  # half the cloth was carried over the other


@pytest.mark.slow
def test_bench_prints_every_row(capsys):
    assert cb.main(["--repeats", "1"]) == 0
    out = capsys.readouterr().out
    for row in ("simulator implicit_euler", "simulator symplectic_euler", "CG rtol 1e-10",
                "CG rtol 0.001", "symplectic Euler, 25", "budget at 1x sync Reacher-v5"):
        assert row in out
    with pytest.raises(SystemExit):
        cb.main(["--repeats", "0"])
