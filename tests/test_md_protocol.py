"""MD protocols: equilibrium of prepared states (independent core check), determinism,
checkpoint/resume, convergence failure, compression path, neighbour list, CLI."""


import numpy as np
import pytest
from builders import interrupting_progress

from quasistatic import Box, ConvergenceError, HertzMindlin, InputError, io
from quasistatic.cli import main
from quasistatic.equilibrium import equilibrium_report
from quasistatic.md import Engine, Settings, compress_isotropic, prepare_state
from quasistatic.md.neighbours import build_pairs

# small and stiff enough to be fast: κ = (E/P)^(2/3) ≈ 1700 at 1 MPa
N, P = 60, 1e6


@pytest.fixture(scope="module")
def state_d():
    return prepare_state("D", n=N, pressure=P, seed=5, progress=False)


@pytest.mark.parametrize("state", ["A", "C"])
def test_prepared_state_passes_core_equilibrium_check(state):
    p = prepare_state(state, n=N, pressure=P, seed=4, progress=False)
    _check_state(p, state)


def test_state_d_passes_core_equilibrium_check(state_d):
    _check_state(state_d, "D")
    # frictional assembly: some springs are loaded, none beyond the Coulomb cone
    cf = state_d.contact_forces
    ft = np.linalg.norm(cf.tangential_force, axis=1)
    assert ft.max() > 0
    assert np.all(ft <= 0.3 * cf.normal_force * (1 + 1e-9))


def _check_state(p, state):
    """The core recomputes forces from its own contact detection and law: criteria 1e-4."""
    rep = equilibrium_report(p)
    assert rep.is_equilibrium(1e-4), str(rep)
    assert abs(rep.pressure / P - 1) < 1e-4
    assert p.material.law.mu == 0.3 and p.material.law.E == 70e9
    md = p.metadata
    assert md["state"] == state and md["seed"] == 4 or state == "D"
    assert rep.n_contacts == len(p.contact_forces)
    # MD's own residuals agree with the independent check (same formulas, other code)
    assert md["residuals"]["force"] == pytest.approx(rep.force_residual, rel=1e-6, abs=1e-12)
    s = p.box.fractional(p.positions)
    assert s.min() >= -0.5 and s.max() < 1.5
    assert 0.5 < md["packing_fraction"] < 0.66 and 3.5 < md["coordination_backbone"] < 7


def test_deterministic_for_a_seed(state_d):
    again = prepare_state("D", n=N, pressure=P, seed=5, progress=False)
    np.testing.assert_array_equal(again.positions, state_d.positions)
    np.testing.assert_array_equal(again.contact_forces.tangential_force, state_d.contact_forces.tangential_force)
    other = prepare_state("D", n=N, pressure=P, seed=6, progress=False)
    assert not np.allclose(other.positions[:5], state_d.positions[:5])


def test_checkpoint_resume_gives_the_same_state(tmp_path, state_d):
    ckpt = tmp_path / "run.ckpt"
    with pytest.raises(KeyboardInterrupt):
        prepare_state("D", n=N, pressure=P, seed=5, progress=interrupting_progress(40), checkpoint=ckpt,
                      checkpoint_interval=0.0)
    assert ckpt.exists()
    resumed = prepare_state("D", n=N, pressure=P, seed=5, progress=False, checkpoint=ckpt)
    # the CPU time counts the killed process's work up to its checkpoint
    assert resumed.metadata["cpu_seconds"] > resumed.metadata["cpu_seconds_this_process"]
    # the checkpoint holds the full state (neighbour list and springs included): bit for bit
    np.testing.assert_array_equal(resumed.positions, state_d.positions)
    np.testing.assert_array_equal(resumed.contact_forces.normal_force, state_d.contact_forces.normal_force)
    # a checkpoint of another run is refused
    with pytest.raises(InputError, match="another run"):
        prepare_state("D", n=N, pressure=P, seed=7, progress=False, checkpoint=ckpt)


def test_a_and_c_share_the_frictionless_assembly(tmp_path):
    shared = tmp_path / "assembly.ckpt"
    kw = {"n": N, "pressure": P, "seed": 4, "progress": False}
    a = prepare_state("A", assembly=shared, **kw)
    assert shared.exists() and "assembly" not in a.metadata
    c = prepare_state("C", assembly=shared, **kw)
    assert c.metadata["assembly"].startswith("continued from")
    # C's CPU time includes the assembly's, made by another run
    assert c.metadata["cpu_seconds"] > c.metadata["cpu_seconds_this_process"]
    # continuing from the stored stage changes nothing, bit for bit, for either recipe
    for state, made in (("C", c), ("A", a)):
        alone = prepare_state(state, **kw)
        again = made if state == "C" else prepare_state("A", assembly=shared, **kw)
        np.testing.assert_array_equal(again.positions, alone.positions)
        np.testing.assert_array_equal(again.contact_forces.tangential_force, alone.contact_forces.tangential_force)
        assert again.metadata["steps"] == alone.metadata["steps"]
    with pytest.raises(InputError, match="another run"):
        prepare_state("C", assembly=shared, **{**kw, "seed": 5})
    with pytest.raises(InputError, match="only states A and C"):
        prepare_state("D", assembly=shared, **kw)


def test_unconverged_run_raises_with_best_state():
    s = Settings(max_inertial_times=0.5)
    with pytest.raises(ConvergenceError, match="did not converge") as exc:
        prepare_state("D", n=N, pressure=P, seed=5, progress=False, settings=s)
    assert exc.value.packing.n == N


def test_compression_path(state_d):
    states = compress_isotropic(state_d, [1e7, 1e8], progress=False)
    phis = [state_d.packing_fraction] + [p.packing_fraction for p in states]
    assert phis[0] < phis[1] < phis[2]
    for p, target in zip(states, [1e7, 1e8]):
        rep = equilibrium_report(p)
        assert rep.is_equilibrium(1e-4), str(rep)
        assert abs(rep.pressure / target - 1) < 1e-4


def test_neighbour_list_triclinic_matches_all_pairs():
    """Cell list in fractional coordinates on a sheared cell = the 27-image all-pairs search."""
    rng = np.random.default_rng(1)
    n = 400
    H = np.array([[10.0, 3.0, 1.0], [0.0, 9.0, -2.0], [0.0, 0.0, 11.0]])
    s = rng.random((n, 3))
    rad = rng.uniform(0.3, 0.5, n)
    skin = 0.2
    widths = 1.0 / np.linalg.norm(np.linalg.inv(H), axis=1)
    ncell = np.floor(widths / (2 * rad.max() + skin)).astype(np.int64)
    assert ncell.min() >= 3
    out = []
    for nc in (ncell, np.zeros(3, np.int64)):
        pi, pj, pk = np.zeros(20 * n, np.int64), np.zeros(20 * n, np.int64), np.zeros((20 * n, 3), np.int64)
        m = build_pairs(s, rad, H, skin, nc, pi, pj, pk)
        assert m > 0
        out.append({(a, b, *k) for a, b, k in zip(pi[:m], pj[:m], map(tuple, pk[:m]))})
    assert out[0] == out[1]
    # too small a capacity is reported, not overrun
    assert build_pairs(s, rad, H, skin, ncell, pi[:5], pj[:5], pk[:5]) == -1


def test_engine_rejects_bad_input():
    box = Box.cubic(1e-2)
    with pytest.raises(InputError, match="shape"):
        Engine(np.zeros((3, 2)), [1e-3] * 3, box, HertzMindlin())
    e = Engine(np.array([[1e-3, 1e-3, 1e-3], [5e-3, 5e-3, 5e-3]]), [1e-3, 1e-3], box, HertzMindlin())
    with pytest.raises(InputError, match="zeta"):
        e.set_damping(1.5)
    with pytest.raises(InputError, match="time step"):
        e.run(1)
    with pytest.raises(InputError, match="state"):
        prepare_state("E", n=N)
    with pytest.raises(InputError, match="pressures"):
        compress_isotropic(None, [-1.0])


def test_cli_prepare_and_compress(tmp_path, capsys):
    out = tmp_path / "d.h5"
    assert main(["prepare", "--state", "D", "--n", str(N), "--pressure", "1e6", "--seed", "5", "--quiet",
                 "-o", str(out)]) == 0
    p = io.load(out)
    assert abs(equilibrium_report(p).pressure / 1e6 - 1) < 1e-4
    log = io.load_log(out)
    assert len(log["packing_fraction"]) > 3 and np.all(np.diff(log["step"]) >= 0)
    assert not (tmp_path / "d.h5.ckpt").exists()
    path = tmp_path / "path.h5"
    assert main(["compress", str(out), "--pressures", "1e7", "--quiet", "-o", str(path)]) == 0
    states, labels = io.load_series(path)
    assert labels == ["1e+07"] and len(states) == 1
    assert io.load(path).packing_fraction == states[-1].packing_fraction
    assert "Phi" in capsys.readouterr().out
    assert main(["compress", str(out), "--pressures", "1e7,x", "-o", str(path)]) == 2
    assert "expected comma-separated" in capsys.readouterr().err


def test_sorting_grains_by_cell_changes_nothing_but_roundoff():
    """Reordering grains at rebuilds (cache locality) is invisible in the outputs."""
    from quasistatic.md import random_gas

    gas = random_gas(300, 0.3, 1e-3, 2, 2500.0, HertzMindlin(70e9, 0.3, 0.3))
    runs = []
    for sort in (False, True):
        e = Engine.from_packing(gas, zeta=0.3, sort=sort)
        rng = np.random.default_rng(0)
        v, w = rng.normal(size=e.v.shape) * 0.1, rng.normal(size=e.w.shape) * 100.0
        e.v[:], e.w[:] = v[e.order], w[e.order]  # engine slots hold grains order[slot]
        e.set_dt(2e-8)
        e.run(3000)
        e.rebuild()
        runs.append((e.to_packing(), e.n_rebuilds, e.order.copy()))
    (a, nra, _), (b, nrb, order) = runs
    assert not np.array_equal(order, np.arange(300))  # it did reorder
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-12)
    ca, cb = a.contact_forces, b.contact_forces
    assert len(ca) == len(cb) > 0
    np.testing.assert_array_equal(ca.i, cb.i)
    np.testing.assert_array_equal(ca.image, cb.image)
    np.testing.assert_allclose(ca.tangential_force, cb.tangential_force, atol=1e-9 * np.abs(ca.normal_force).max())


def test_per_axis_stress_control(state_d):
    """Axes 1 and 2 stress-controlled at 1.2 P, axis 3 held fixed: σ11 = σ22 = 1.2 P."""
    e = Engine.from_packing(state_d, zeta=0.98)
    ti = e.inertial_time(P)
    e.set_dt(0.04 * e.collision_time(1.2 * P))
    e.set_fire(True)
    e.set_axis_control([1.2 * P, 1.2 * P, 0.0], [True, True, False], [0.0, 0.0, 0.0], ti, 1e-3 / ti)
    h33 = e.H[2, 2]
    for _ in range(300):
        e.run(200)
        c = e.check()
        if c.force_residual < 1e-4 and np.all(np.abs(np.diag(c.stress)[:2] / (1.2 * P) - 1) < 1e-4):
            break
    assert c.force_residual < 1e-4
    np.testing.assert_allclose(np.diag(c.stress)[:2], 1.2 * P, rtol=1e-4)
    assert e.H[2, 2] == h33  # axis 3 held fixed


def test_cli_prepare_unconverged_saves_best_state(tmp_path, capsys):
    out = tmp_path / "x.h5"
    code = main(["prepare", "--state", "D", "--n", str(N), "--pressure", "1e6", "--max-inertial-times", "0.5",
                 "--quiet", "-o", str(out)])
    assert code == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "did not converge" in err and "x.unconverged.h5" in err
    assert io.load(tmp_path / "x.unconverged.h5").n == N
