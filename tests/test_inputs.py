"""Bad input gives a clear QuasistaticError naming the field, never a numpy traceback."""

import numpy as np
import pytest

import quasistatic as q
from quasistatic.elasticity import elastic_tensor
from quasistatic.lattices import lattice


def test_nan_and_negative_radii():
    box = q.Box.cubic(1.0)
    with pytest.raises(q.InputError, match="radii"):
        q.Packing(np.zeros((2, 3)) + 0.5, [0.1, -0.1], box)
    with pytest.raises(q.InputError, match="radii"):
        q.Packing(np.zeros((2, 3)) + 0.5, [0.1, np.nan], box)
    with pytest.raises(q.InputError, match="positions.*non-finite"):
        q.Packing([[np.nan, 0, 0]], [0.1], box)
    with pytest.raises(q.InputError, match="shape"):
        q.Packing(np.zeros((3, 2)), [0.1] * 3, box)
    with pytest.raises(q.InputError, match="expected shape"):
        q.Packing(np.zeros((3, 3)), [0.1] * 2, box)


def test_box_errors():
    with pytest.raises(q.InputError, match="box.matrix"):
        q.Box(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(q.InputError, match="box.matrix"):
        q.Box(np.ones((3, 3)))
    with pytest.raises(q.InputError, match="outside the box"):
        q.Packing([[5.0, 0.5, 0.5]], [0.1], q.Box.cubic(1.0))
    with pytest.raises(q.InputError, match="touch itself"):
        q.Packing([[0.5, 0.5, 0.5]], [0.6], q.Box.cubic(1.0))


def test_duplicates_and_huge_overlaps():
    p = lattice("fcc", 2)
    dup = q.Packing(np.vstack([p.positions, p.positions[:1]]), np.append(p.radii, p.radii[0]), p.box)
    with pytest.raises(q.InputError, match="duplicate grains 0 and 32"):
        q.find_contacts(dup)
    big = q.Packing(p.positions, p.radii * 1.2, p.box)
    with pytest.raises(q.InputError, match="overlapping"):
        q.find_contacts(big)


def test_no_contacts_and_floppy():
    p = lattice("fcc", 2)
    loose = q.Packing(p.positions, p.radii * 0.9, p.box)
    with pytest.raises(q.InputError, match="no contacts"):
        elastic_tensor(loose)
    with pytest.raises(q.StiffnessError, match="stability"):
        elastic_tensor(lattice("sc", 3), law=q.Linear(1e4, 0.0, 0.0))


def test_law_parsing():
    assert q.parse_law("hertz-mindlin:E=70e9,nu=0.3,mu=0.3") == q.HertzMindlin(70e9, 0.3, 0.3)
    assert q.parse_law("linear:kn=1e3,kt=0,mu=0") == q.Linear(1e3, 0.0, 0.0)
    for bad, msg in [("spring:k=1", "unknown law"), ("linear:kn", "KEY=VALUE"), ("linear:kn=x", "not a number"),
                     ("linear:foo=1", "unknown parameter"), ("hertz-mindlin:nu=0.7", "nu"),
                     ("linear:kn=-1", "kn")]:
        with pytest.raises(q.InputError, match=msg):
            q.parse_law(bad)


def test_hertz_law_formulas():
    law = q.HertzMindlin(70e9, 0.3, 0.3)
    d, h = 1e-3, 1e-7
    rstar = d / 4
    fn = law.normal_force(h, rstar)
    assert fn == pytest.approx(70e9 * d**0.5 * h**1.5 / (3 * (1 - 0.09)), rel=1e-14)
    assert law.normal_stiffness(h, rstar) == pytest.approx(1.5 * fn / h, rel=1e-14)
    kt = law.tangential_stiffness(h, rstar)
    assert kt == pytest.approx(70e9 * d**0.5 * h**0.5 / (1.7 * 1.3), rel=1e-14)
    assert kt / law.normal_stiffness(h, rstar) == pytest.approx(2 * 0.7 / 1.7, rel=1e-14)
    # dF/dh numerically
    e = 1e-6 * h
    assert (law.normal_force(h + e, rstar) - law.normal_force(h - e, rstar)) / (2 * e) == pytest.approx(
        law.normal_stiffness(h, rstar), rel=1e-9)
    assert law.overlap_for_force(fn, rstar) == pytest.approx(h, rel=1e-12)


def test_extreme_box_lengths_and_gas():
    with pytest.raises(q.InputError, match="box.matrix"):
        q.Box(np.diag([1e103, 1e103, 0.0]))
    assert q.Box.cubic(1e100).volume == pytest.approx(1e300)
    from quasistatic.equilibrium import equilibrium_report
    gas = q.Packing([[0.1, 0.1, 0.1], [0.5, 0.5, 0.5], [0.521, 0.5, 0.5]], [0.01, 0.0106, 0.0106], q.Box.cubic(1.0))
    rep = equilibrium_report(gas)
    assert rep.n_contacts == 1 and not rep.is_equilibrium()
