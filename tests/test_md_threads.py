"""The MD step on several threads (quasistatic.md.parallel): one thread is the serial
kernels bit for bit, K threads give the same bits for the same K, and agree with one thread
to rounding; checkpoints resume bit for bit; bad thread counts are refused."""

import numba
import numpy as np
import pytest

from quasistatic.errors import InputError
from quasistatic.md import Engine, layout, prepare_state
from quasistatic.md import engine as engine_module
from quasistatic.md.integrate import run_steps

P = 1e6
TWO = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba has one thread (NUMBA_NUM_THREADS=1)")
STATE = ("s", "v", "w", "F", "T", "H", "L", "ft", "nold", "hold", "cnt", "out", "par", "dyn", "pi", "pj", "pk")


@pytest.fixture(scope="module")
def dense():
    """A dense frictional packing (recipe D, μ = 0.3, N = 300, Φ ≈ 0.60) at 1 MPa."""
    return prepare_state("D", n=300, pressure=P, seed=3, progress=False)


def engine(pack, threads=1, seed=1, fire=False):
    """``pack`` under isotropic pressure control towards 2 P, with random velocities of 10 %
    of ⟨d⟩/τ_i (the springs load and slide, contacts open and close, the list is rebuilt
    every hundred steps or so) and damping."""
    e = Engine.from_packing(pack, zeta=0.3, threads=threads)
    ti = e.inertial_time(P)
    e.set_dt(0.04 * e.collision_time(2 * P))
    e.set_pressure_control(2 * P, 5 * ti, 0.05 / ti)
    e.set_fire(fire)
    rng = np.random.default_rng(seed)
    e.v[:] = rng.normal(size=e.v.shape) * 0.1 * e.mean_diameter / ti
    return e


def serial_run(e, nsteps):
    """The engine's run written out with the serial kernel (integrate.run_steps) itself."""
    done = 0
    while done < nsteps:
        k = run_steps(nsteps - done, e.s, e.v, e.w, e.F, e.T, e.radii, e.mass, e.inertia, e.H, e.Hinv, e.L,
                      e.sref, e.Fref, e.pi, e.pj, e.pk, e.ft, e.nold, e.hold, e.npair, e.cnt, e.par, e.ipar,
                      e.dyn, e.out)
        done += k
        if e.dyn[layout.D_REBUILD]:
            e._rebuild()


def assert_same(a, b):
    for name in STATE:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_one_thread_is_the_serial_kernel(dense, monkeypatch):
    """threads=1 (the default) calls the serial kernels only and gives their bits, over a few
    hundred steps with pressure control and rebuilds."""
    ref = engine(dense)
    serial_run(ref, 400)

    def refuse(*args):
        raise AssertionError("a K-part kernel called with one thread")

    monkeypatch.setattr(engine_module, "run_steps_par", refuse)
    monkeypatch.setattr(engine_module, "compute_forces_par", refuse)
    e = engine(dense)
    assert e.threads == 1
    e.run(400)
    assert e.n_rebuilds > 1 and e.out[layout.O_NC] > 0
    assert_same(e, ref)


@TWO
@pytest.mark.parametrize("fire", [False, True])
def test_two_threads_repeat_their_bits(dense, fire):
    """Two runs on two threads give the same bits, and so does the run cut into calls
    (plain damped MD and FIRE)."""
    a, b = engine(dense, 2, fire=fire), engine(dense, 2, fire=fire)
    a.run(300)
    for _ in range(3):
        b.run(100)
    assert a.n_rebuilds > 1 or fire  # (FIRE quenches the motion: no rebuild)
    assert_same(a, b)


@TWO
@pytest.mark.parametrize("fire", [False, True])
def test_two_threads_agree_with_one_to_rounding(dense, fire):
    """Two threads against one after 100 steps.  The parts sum each grain's force and the
    stress in another grouping: differences of an ulp or so (1e-16 relative) per step, which
    the dynamics of a dense packing carries and amplifies over 100 steps to ~1e-15 of ⟨d⟩
    in the positions (measured: 9e-16 ⟨d⟩ after 100 steps, 1e-14 after 400, 2e-12 after
    2000: the chaotic growth of a dense packing); the bound 1e-12 ⟨d⟩ leaves a factor 1000
    and is far below any physical difference (a dropped or doubled contact force moves
    grains by ~1e-9 ⟨d⟩ in one step).  Net forces agree to ~1e-12 of the mean contact force
    (bound 1e-9).  Under FIRE the growth is faster (the step grows to 4 times the MD step,
    the velocities are steered along the forces): a change of 1e-16 in the fractional
    positions of one thread's run grows to 4e-10 ⟨d⟩ in the same 100 steps, and two threads
    differ by 5e-11 ⟨d⟩ (the overlaps, ~1e-3 ⟨d⟩, and the forces then by ~1e-7 relative);
    bounds 1e-8 ⟨d⟩ and 1e-5 of the mean contact force.  The integers (the pair list, the
    contact counts) and FIRE's step and counters are the same."""
    a, b = engine(dense, 1, fire=fire), engine(dense, 2, fire=fire)
    a.run(100)
    b.run(100)
    d = a.mean_diameter
    tol = 1e-8 if fire else 1e-12
    assert np.abs(b.positions() - a.positions()).max() <= tol * d
    np.testing.assert_allclose(b.H, a.H, rtol=tol, atol=0)
    fscale = a.out[layout.O_SUMFN] / a.out[layout.O_NC]
    assert np.abs(b.F - a.F).max() <= (1e-5 if fire else 1e-9) * fscale
    np.testing.assert_allclose(b.stress(), a.stress(), rtol=100 * tol, atol=100 * tol * np.abs(a.stress()).max())
    for name in ("pi", "pj", "pk", "cnt"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.dyn, b.dyn)  # FIRE's steps and counters alike


@TWO
def test_two_threads_resume_from_a_state_bit_for_bit(dense):
    """A state saved mid-run (as a checkpoint holds it) continues with the same bits, and
    keeps its thread count."""
    a = engine(dense, 2)
    a.run(150)
    d = a.state_dict()
    assert d["threads"] == 2
    a.run(150)
    b = Engine.from_state_dict(d)
    assert b.threads == 2
    b.run(150)
    assert_same(a, b)
    # a state saved before the engine had threads runs on one
    old = {k: v for k, v in d.items() if k not in ("threads", "nfirst")}
    assert Engine.from_state_dict(old).threads == 1


@TWO
def test_static_evaluation_on_two_threads(dense):
    """A rebuild's force evaluation (compute_forces_par) agrees with the serial one."""
    a, b = engine(dense, 1), engine(dense, 2)
    a.rebuild()
    b.rebuild()
    np.testing.assert_allclose(b.F, a.F, rtol=0, atol=1e-12 * np.abs(a.F).max())
    np.testing.assert_array_equal(a.cnt, b.cnt)
    np.testing.assert_allclose(b.out, a.out, rtol=1e-12, atol=1e-12 * np.abs(a.out).max())


@pytest.mark.parametrize("bad", [0, -1, numba.config.NUMBA_NUM_THREADS + 1, 1.5, "2", True, None])
def test_bad_thread_counts_are_refused(dense, bad):
    with pytest.raises(InputError, match="threads"):
        Engine.from_packing(dense, threads=bad)
    e = Engine.from_packing(dense)
    with pytest.raises(InputError, match="threads"):
        e.threads = bad
    assert e.threads == 1
