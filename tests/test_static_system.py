"""StaticSystem: the static set-up built once per packing, and the work it saves (counted)."""

import importlib
from pathlib import Path

import numpy as np
import pytest

import quasistatic as q
from quasistatic import io
from quasistatic.cli import main
from quasistatic.elasticity import elastic_tensor
from quasistatic.lattices import lattice
from quasistatic.stability import stability
from quasistatic.static import StaticSystem, as_static_system, static_system
from quasistatic.texture import texture

#: every module that detects contacts or assembles a stiffness matrix for the analysis
MODULES = ("quasistatic.static", "quasistatic.stability", "quasistatic.equilibrium", "quasistatic.texture",
           "quasistatic.elasticity", "quasistatic.assembly", "quasistatic.study", "quasistatic.cli.moduli",
           "quasistatic.cli.stability", "quasistatic.network", "quasistatic.cli.info")


@pytest.fixture
def counts(monkeypatch):
    """Counts of contact detections (per packing, by positions) and of assemblies with prestress."""
    import quasistatic.assembly as A
    import quasistatic.contacts as C

    out = {"detections": {}, "assemblies": 0, "assemblies_prestress_free": 0}
    find, assemble = C.find_contacts, A.assemble

    def counted_find(packing, *a, **k):
        key = _key(packing)
        out["detections"][key] = out["detections"].get(key, 0) + 1
        return find(packing, *a, **k)

    def counted_assemble(*a, **k):
        out["assemblies" if k.get("prestress", True) else "assemblies_prestress_free"] += 1
        return assemble(*a, **k)

    for name in MODULES:
        mod = importlib.import_module(name)
        if hasattr(mod, "find_contacts"):
            monkeypatch.setattr(mod, "find_contacts", counted_find)
        if hasattr(mod, "assemble"):
            monkeypatch.setattr(mod, "assemble", counted_assemble)
    return out


def _packing():
    from builders import disordered_fcc

    return disordered_fcc(seed=4, cells=2)


def _max_detections(counts):
    return max(counts["detections"].values())


def _key(packing):
    return packing.positions.tobytes() + packing.radii.tobytes()


def test_moduli_command_detects_and_assembles_once(tmp_path, counts, capsys):
    path = tmp_path / "p.h5"
    io.save(path, _packing())
    assert main(["moduli", str(path), "--json", "--allow-unbalanced"]) == 0
    assert _max_detections(counts) == 1 and len(counts["detections"]) == 1
    assert counts["assemblies"] == 1


def test_stability_command_detects_once_and_assembles_k_and_k0_once(tmp_path, counts, capsys):
    path = tmp_path / "p.h5"
    io.save(path, _packing())
    assert main(["stability", str(path), "--json"]) == 0
    # one detection of the packing's contacts (the near-contact check searches a grown copy)
    key = next(iter(counts["detections"]))
    assert counts["detections"][key] == 1
    assert counts["assemblies"] == 1 and counts["assemblies_prestress_free"] == 1


@pytest.mark.filterwarnings("ignore::quasistatic.classify.ExtrapolationWarning")  # an fcc lattice is no A-D state
def test_study_analysis_detects_and_assembles_once_per_packing(tmp_path, counts):
    from quasistatic.study import analyse

    p = lattice("fcc", 3, 1e-3, 1e-4)
    series = [p, p.deformed(np.eye(3) * (1 - 1e-5))]
    io.save(tmp_path / "A_seed1.h5", series[0], series=series, labels=["1e4", "1e5"])
    analyse(tmp_path)
    # each stored packing's contacts are found once (the stability's near-contact check searches a grown copy)
    assert [counts["detections"].get(_key(p), 0) for p in io.load_series(tmp_path / "A_seed1.h5")[0]] == [1, 1]
    assert counts["assemblies"] == 2


def test_verbs_accept_the_system_and_agree_with_a_bare_packing():
    p = _packing()
    st = static_system(p)
    assert elastic_tensor(st).shear_modulus == elastic_tensor(p).shear_modulus
    assert stability(st).margin == stability(p).margin
    assert texture(st).n2 == texture(p).n2
    assert st.solver() is st.solver()  # the factor is built once per options
    assert as_static_system(st) is st


def test_options_that_contradict_the_system_are_refused():
    st = static_system(lattice("fcc", 2, 1e-3, 1e-4))
    with pytest.raises(q.InputError, match="prestress=False"):
        elastic_tensor(st, prestress=False)
    with pytest.raises(q.InputError, match="sliding"):
        stability(st, sliding="free")
    with pytest.raises(q.InputError, match="Packing or a StaticSystem"):
        elastic_tensor("p.h5")


def test_system_arrays_are_read_only():
    st = StaticSystem(lattice("fcc", 2, 1e-3, 1e-4))
    with pytest.raises(ValueError):
        st.rattlers[0] = True
    with pytest.raises(ValueError):
        st.backbone[0] = False


@pytest.mark.filterwarnings("ignore::quasistatic.classify.ExtrapolationWarning")  # fcc is no A-D state
def test_package_exports_the_main_verbs():
    import quasistatic as qs

    for name in ("elastic_tensor", "stability", "equilibrium_report", "texture", "classify", "load", "save",
                 "lattice", "static_system", "StaticSystem", "prepare_state"):
        assert name in qs.__all__ and callable(getattr(qs, name)), name
    p = qs.lattice("fcc", 2, 1e-3, 1e-4)
    st = qs.static_system(p)
    assert qs.elastic_tensor(st).shear_modulus > 0
    assert qs.stability(st).verdict == "stable"  # the module of that name, called: its verb
    assert qs.texture(st).n2 == pytest.approx(1 / 3)
    assert qs.classify(qs.elastic_tensor(st)).label in "ABCD"
    # and the modules stay modules
    import quasistatic.stability as stability_module
    from quasistatic.stability import StabilityResult, stability

    assert stability_module is qs.stability and callable(stability) and isinstance(qs.stability(st), StabilityResult)
    assert Path(qs.__file__).name == "__init__.py"
