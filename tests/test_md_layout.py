"""The index layout of the MD arrays (quasistatic/md/layout.py): defined in one place, tiling
its arrays, and read the same way by the kernels and the engine."""

import ast
import math
import re
from pathlib import Path

import numpy as np
import pytest

from quasistatic import HertzMindlin
from quasistatic.lattices import lattice
from quasistatic.md import Engine, layout
from quasistatic.md.engine import law_constants
from quasistatic.md.forces import scratch
from quasistatic.md.integrate import control_rates, run_steps

MD = Path(layout.__file__).parent
#: the names of the layout: array entries, sizes, law codes, the block of the force loop
LAYOUT_NAME = re.compile(r"^([OPIDB]_[A-Z0-9_]+|N_[A-Z_]+|LAW_[A-Z_]+|BLOCK)$")
#: entries spanning several slots
WIDTH = {"O_SIG": 9, "O_MOD": 3, "O_SIGK": 9, "P_TARGET": 3, "P_RATE": 3, "P_FIRE": 7, "I_AXIS": 3}


def _entries(prefix: str) -> dict:
    return {k: v for k, v in vars(layout).items() if k.startswith(prefix) and not k.startswith("P_FIRE_")}


@pytest.mark.parametrize("prefix, size", [("O_", layout.N_OUT), ("P_", layout.N_PAR), ("I_", layout.N_IPAR),
                                          ("D_", layout.N_DYN), ("B_", layout.N_BLOCK_ROWS)])
def test_the_entries_tile_their_array(prefix, size):
    """Every slot of each packed array belongs to exactly one named entry."""
    owner = {}
    for name, start in _entries(prefix).items():
        for slot in range(start, start + WIDTH.get(name, 1)):
            assert slot not in owner, f"{name} overlaps {owner.get(slot)} at {slot}"
            owner[slot] = name
    assert sorted(owner) == list(range(size))


def test_sub_entries_and_sizes():
    assert [getattr(layout, f"P_FIRE_{k}") for k in ("DTMAX", "DTMIN", "INC", "DEC", "ALPHA0", "FALPHA", "NMIN")] \
        == list(range(layout.P_FIRE, layout.P_FIRE + 7))
    # the pair loop accumulates the leading entries of out, O_SIG … O_HMAX
    assert layout.O_SIG == 0 and layout.N_ACC == layout.O_HMAX + 1
    assert max(layout.O_SIG + 8, layout.O_MOD + 2, layout.O_BMOD, layout.O_EEL, layout.O_NC, layout.O_SUMFN) \
        < layout.N_ACC <= min(layout.O_SIGK, layout.O_EKIN, layout.O_POWER)
    codes = [layout.LAW_HERTZ, layout.LAW_LINEAR, layout.LAW_HERTZ_NO_RESCALE, layout.LAW_HERTZ_NO_AFFINE]
    assert sorted(codes) == [0, 1, 2, 3]
    blk, idx, acc = scratch()
    assert blk.shape == (layout.N_BLOCK_ROWS * layout.BLOCK,) and idx.shape == (layout.BLOCK,)
    assert acc.shape == (layout.N_ACC,)


def test_the_layout_is_defined_only_in_layout_py():
    """No other module of md/ defines a layout name, and none indexes the packed arrays
    (out and its accumulator acc, par, ipar, dyn) with a bare number."""
    packed = {"out", "par", "ipar", "dyn", "acc"}
    for path in sorted(MD.glob("*.py")):
        tree = ast.parse(path.read_text())
        if path.name != "layout.py":
            for node in tree.body:
                targets = node.targets if isinstance(node, ast.Assign) else []
                names = [n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)]
                assert not [n for n in names if LAYOUT_NAME.match(n)], f"{path.name} defines {names}"
        for node in ast.walk(tree):
            if isinstance(node, ast.Subscript):
                base = node.value.attr if isinstance(node.value, ast.Attribute) else getattr(node.value, "id", "")
                if base in packed:
                    assert not (isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, int)), \
                        f"{path.name}:{node.lineno}: {base}[{node.slice.value}] indexed by a bare number"


@pytest.fixture(scope="module")
def engine():
    """A small frictional Hertz–Mindlin state in motion: an FCC crystal pressed 1e-3 d,
    random velocities and spins, 300 undamped steps (the springs loaded)."""
    p = lattice("fcc", 2, 1e-3, 1e-3)
    e = Engine.from_packing(p, law=HertzMindlin(70e9, 0.3, 0.3))
    rng = np.random.default_rng(7)
    e.v[:] = rng.normal(size=e.v.shape) * 1e-3
    e.w[:] = rng.normal(size=e.w.shape)
    e.set_dt(0.02 * e.collision_time(1e6))
    e.run(300)
    return e


def _contact_sums(e: Engine) -> dict:
    """What out holds after a force evaluation, recomputed in numpy from the contacts."""
    cf = e.contact_forces()
    order = np.argsort(e.order)  # engine slot of each original grain
    si, sj = order[cf.i], order[cf.j]
    l = (e.s[sj] - e.s[si] + cf.image) @ e.H.T
    d = np.linalg.norm(l, axis=1)
    n = l / d[:, None]
    rad = e.radii
    h = rad[si] + rad[sj] - d
    rs = rad[si] * rad[sj] / (rad[si] + rad[sj])
    f = cf.normal_force[:, None] * n + cf.tangential_force
    kn = e.law.normal_stiffness(h, rs)
    kt = e.law.tangential_stiffness(h, rs)
    return {"sig": np.einsum("ca,cb->ab", f, l), "mod": np.sum(kn[:, None] * (n * l) ** 2, axis=0),
            "bmod": float(np.sum(kn * d * d)), "nc": len(cf), "sumfn": float(cf.normal_force.sum()),
            "hmax": float(h.max()), "eel": float(np.sum(0.4 * cf.normal_force * h
                                                         + np.sum(cf.tangential_force**2, axis=1) / (2 * kt)))}


def test_out_holds_what_its_names_say(engine):
    """The sums of a force evaluation (static, zeta = 0: elastic forces and the stored
    springs) and the kinetic sums sit where layout says."""
    e = engine
    assert e.out.shape == (layout.N_OUT,)
    e.rebuild()  # a static evaluation at the current state, then the kinetic sums
    out, ref = e.out, _contact_sums(e)
    assert np.abs(e.ft[:e.npair]).max() > 0  # the springs carry force
    scale = np.abs(ref["sig"]).max()
    np.testing.assert_allclose(out[layout.O_SIG:layout.O_SIG + 9].reshape(3, 3), ref["sig"], rtol=0,
                               atol=1e-12 * scale)
    np.testing.assert_allclose(out[layout.O_MOD:layout.O_MOD + 3], ref["mod"], rtol=1e-12)
    assert out[layout.O_BMOD] == pytest.approx(ref["bmod"], rel=1e-12)
    assert out[layout.O_NC] == ref["nc"] == e.contact_mask().sum()
    assert out[layout.O_SUMFN] == pytest.approx(ref["sumfn"], rel=1e-12)
    assert out[layout.O_HMAX] == pytest.approx(ref["hmax"], rel=1e-9)
    assert out[layout.O_EEL] == pytest.approx(ref["eel"], rel=1e-12) == e.elastic_energy
    sigk = np.einsum("i,ia,ib->ab", e.mass, e.v, e.v)
    np.testing.assert_allclose(out[layout.O_SIGK:layout.O_SIGK + 9].reshape(3, 3), sigk, rtol=1e-12)
    assert out[layout.O_EKIN] == pytest.approx(e.kinetic_energy, rel=1e-12)
    np.testing.assert_allclose(e.stress(kinetic=False), ref["sig"] / e.volume, rtol=0, atol=1e-12 * scale / e.volume)


def test_par_ipar_dyn_hold_what_the_engine_set(engine):
    e = engine
    assert (e.par.shape, e.ipar.shape, e.dyn.shape) == ((layout.N_PAR,), (layout.N_IPAR,), (layout.N_DYN,))
    code, c1, c2, c3 = law_constants(e.law)
    assert e.ipar[layout.I_LAW] == code == layout.LAW_HERTZ
    assert list(e.par[[layout.P_C1, layout.P_C2, layout.P_C3, layout.P_MU]]) == [c1, c2, c3, e.law.mu]
    assert e.par[layout.P_SKIN] == e.skin and e.par[layout.P_RMAX] == e.radii.max()
    assert e.par[layout.P_VOL] == pytest.approx(e.volume, rel=1e-14)
    assert e.par[layout.P_MTOT] == pytest.approx(e.mass.sum(), rel=1e-14)
    assert e.par[layout.P_TAUC] == e.control_floor == Engine.CONTROL_FLOOR
    e.set_damping(0.3)
    assert e.par[layout.P_ZETA] == 0.3
    e.set_damping(0.0)
    assert e.dyn[layout.D_DT] == e.dt
    e.set_fire(True, 2.0)
    assert e.ipar[layout.I_FIRE] == 1 and e.par[layout.P_FIRE_DTMAX] == 2.0 * e.dt
    assert e.par[layout.P_FIRE_DTMIN] == 0.02 * e.dt
    assert e.dyn[layout.D_ALPHA] == e.par[layout.P_FIRE_ALPHA0] == 0.1 and e.dyn[layout.D_NPOS] == 0
    e.set_fire(False)


def test_the_controller_reads_the_layout(engine):
    """control_rates with the engine's arrays gives the rates of its docstring, computed
    here from the named entries."""
    e = engine
    vol = e.par[layout.P_VOL]
    rho = e.par[layout.P_MTOT] / vol
    sig = (e.out[layout.O_SIG:layout.O_SIG + 9] + e.out[layout.O_SIGK:layout.O_SIGK + 9]).reshape(3, 3) / vol
    L = np.zeros((3, 3))
    e.set_pressure_control(2.0 * np.trace(sig) / 3, tau=1e-9, rate_cap=1e9)
    assert e.ipar[layout.I_ISO] == 1
    assert np.all(e.par[layout.P_TARGET:layout.P_TARGET + 3] == e.par[layout.P_TARGET])
    control_rates(e.out, e.par, e.ipar, L)
    bmod = e.out[layout.O_BMOD] / (9 * vol)
    tau = max(e.par[layout.P_TAU], e.par[layout.P_TAUC] * vol ** (1 / 3) * math.sqrt(rho / bmod))
    rate = (np.trace(sig) / 3 - e.par[layout.P_TARGET]) / (3 * bmod * tau)
    np.testing.assert_allclose(np.diag(L), [rate] * 3, rtol=1e-12)
    e.set_axis_control((0.0, 0.0, 2.0 * sig[2, 2]), (False, False, True), (1.0, -2.0, 0.0), tau=1e-9, rate_cap=1e9)
    assert list(e.ipar[layout.I_AXIS:layout.I_AXIS + 3]) == [0, 0, 1] and e.ipar[layout.I_ISO] == 0
    control_rates(e.out, e.par, e.ipar, L)
    mod = e.out[layout.O_MOD + 2] / vol
    tau = max(e.par[layout.P_TAU], e.par[layout.P_TAUC] * vol ** (1 / 3) * math.sqrt(rho / mod))
    np.testing.assert_allclose(np.diag(L), [1.0, -2.0, (sig[2, 2] - 2.0 * sig[2, 2]) / (mod * tau)], rtol=1e-12)
    e.set_fixed_cell()


def test_the_stepping_loop_reports_through_dyn_and_out(engine):
    """run_steps on a copy of the state: the FIRE power lands in out[O_POWER], and with no
    skin left the loop stops after one step asking for a rebuild in dyn[D_REBUILD]."""
    e = engine
    d = {k: np.array(v) for k, v in e.state_dict().items() if isinstance(v, np.ndarray)}
    terms = np.concatenate([(d["F"] * d["v"]).ravel(), (d["T"] * d["w"]).ravel()])
    d["par"][layout.P_SKIN] = 0.0
    d["ipar"][layout.I_FIRE] = 1
    d["dyn"][layout.D_ALPHA] = 0.1
    d["dyn"][layout.D_NPOS] = 0.0
    done = run_steps(10, d["s"], d["v"], d["w"], d["F"], d["T"], d["radii"], d["mass"], d["inertia"], d["H"],
                     d["Hinv"], d["L"], d["sref"], d["Fref"], d["pi"], d["pj"], d["pk"], d["ft"], d["nold"],
                     d["hold"], e.npair, d["cnt"], d["par"], d["ipar"], d["dyn"], d["out"])
    assert done == 1 and d["dyn"][layout.D_REBUILD] == 1.0
    assert abs(d["out"][layout.O_POWER] - terms.sum()) <= 1e-12 * np.abs(terms).sum()
    assert d["dyn"][layout.D_NPOS] == (1.0 if d["out"][layout.O_POWER] > 0 else 0.0)
