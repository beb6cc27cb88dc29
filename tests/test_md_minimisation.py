"""The frictionless assembly by minimisation (prepare_state(..., assembly_protocol="minimisation")):
static equilibrium by the core's independent check, determinism, checkpoint/resume bit for
bit (also across a return to the last jammed state), the shared assembly of A and C, bad
options."""

import numpy as np
import pytest
from builders import interrupting_progress

from quasistatic import InputError
from quasistatic.equilibrium import equilibrium_report
from quasistatic.md import prepare_state
from quasistatic.md import protocol as proto

# as tests/test_md_protocol.py: κ = (E/P)^(2/3) ≈ 1700 at 1 MPa
N, P = 60, 1e6
KW = {"n": N, "pressure": P, "seed": 4, "progress": False, "assembly_protocol": "minimisation"}


@pytest.fixture(scope="module")
def state_a():
    return prepare_state("A", **KW)


def _overshooting_estimate(monkeypatch):
    """Φ_J estimated 0.02 too low: the first decompression step unjams the packing, so the
    search returns to the last jammed state and bisects."""
    real = proto._jamming_estimate
    monkeypatch.setattr(proto, "_jamming_estimate", lambda ctl, eng, law: real(ctl, eng, law) - 0.02)


def _same(a, b):
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.contact_forces.normal_force, b.contact_forces.normal_force)
    np.testing.assert_array_equal(a.contact_forces.tangential_force, b.contact_forces.tangential_force)
    assert a.metadata["steps"] == b.metadata["steps"]


def test_minimised_state_a_passes_core_equilibrium_check(state_a):
    rep = equilibrium_report(state_a)
    # the run's criteria (force, torque 1e-4 of <F_N>, pressure 1e-4), recomputed by the core
    assert rep.is_equilibrium(1e-4), str(rep)
    assert abs(rep.pressure / P - 1) < 1e-4
    md = state_a.metadata
    assert md["residuals"]["force"] == pytest.approx(rep.force_residual, rel=1e-6, abs=1e-12)
    assert md["residuals"]["kinetic"] <= 1e-8
    assert md["assembly_protocol"] == "minimisation" and state_a.material.law.mu == 0.3
    _check_search(md["minimisation"])
    # a random close packing of 60 frictionless spheres at 1 MPa (no crystal: Φ < 0.66;
    # frictionless isostatic backbone: z* >= 6 - 12/N_backbone)
    assert 0.60 < md["packing_fraction"] < 0.66 and 5.7 < md["coordination_backbone"] < 6.6


def _check_search(hist):
    """The search ends on its one accepted state, within a factor MINIMISATION_WINDOW of P*;
    every state before it is above or below the window; the first is the fast
    compression's, at Φ >= MINIMISATION_START_PHI."""
    w = proto.MINIMISATION_WINDOW
    assert hist["result"][-1] == "accepted" and "accepted" not in hist["result"][:-1]
    assert 1 / w <= hist["p_ratio"][-1] <= w
    for r, ratio in zip(hist["result"], hist["p_ratio"]):
        assert (r == "above" and ratio > w) or (r == "below" and ratio < 1 / w) or r == "accepted"
    assert hist["phi"][0] >= proto.MINIMISATION_START_PHI
    assert np.all(np.diff(hist["steps"]) > 0)


def test_minimisation_is_deterministic_and_differs_from_compaction(state_a):
    _same(prepare_state("A", **KW), state_a)
    other = prepare_state("A", **{**KW, "seed": 5})
    assert not np.allclose(other.positions[:5], state_a.positions[:5])
    compacted = prepare_state("A", **{**KW, "assembly_protocol": "compaction"})
    assert "assembly_protocol" not in compacted.metadata
    assert not np.allclose(compacted.positions[:5], state_a.positions[:5])


def test_return_to_the_last_jammed_state_and_resume_bit_for_bit(tmp_path, monkeypatch):
    _overshooting_estimate(monkeypatch)
    counting = interrupting_progress(0)  # counts the checks of a whole run (never raises)
    whole = prepare_state("A", **{**KW, "progress": counting})
    hist = whole.metadata["minimisation"]
    _check_search(hist)
    assert "below" in hist["result"]
    assert equilibrium_report(whole).is_equilibrium(1e-4)
    # the state after a "below" is decompressed from the last jammed one: between the two
    k = hist["result"].index("below")
    jammed = min(phi for phi, r in zip(hist["phi"][:k], hist["result"][:k]) if r == "above")
    assert hist["phi"][k] < hist["phi"][k + 1] < jammed
    # killed at several points (fast compression, minimisations, around the return to the
    # jammed state, equilibration): a resumed run ends in exactly the same state
    for frac in (0.1, 0.3, 0.5, 0.7, 0.9):
        ckpt = tmp_path / f"run{frac}.ckpt"
        with pytest.raises(KeyboardInterrupt):
            prepare_state("A", **{**KW, "progress": interrupting_progress(int(frac * counting.calls))},
                          checkpoint=ckpt, checkpoint_interval=0.0)
        resumed = prepare_state("A", **KW, checkpoint=ckpt)
        _same(resumed, whole)
        assert resumed.metadata["minimisation"] == hist


def test_a_and_c_share_the_minimised_assembly(tmp_path):
    shared = tmp_path / "assembly.ckpt"
    a = prepare_state("A", assembly=shared, **KW)
    c = prepare_state("C", assembly=shared, **KW)
    assert c.metadata["assembly"].startswith("continued from")
    assert c.metadata["minimisation"] == a.metadata["minimisation"]
    _same(c, prepare_state("C", **KW))
    assert equilibrium_report(c).is_equilibrium(1e-4)
    # an assembly made by the other protocol is another run's
    with pytest.raises(InputError, match="another run"):
        prepare_state("C", assembly=shared, **{**KW, "assembly_protocol": "compaction"})


def test_start_below_jamming_is_compressed_until_jammed(monkeypatch):
    # the fast compression stopped far below jamming: the minimised states unjam, and the
    # volume shrinks by MINIMISATION_COMPRESSION_STEP (in Φ) until one is jammed above P*
    monkeypatch.setattr(proto, "MINIMISATION_START_PHI", 0.58)
    monkeypatch.setattr(proto, "MINIMISATION_COMPRESSION_STEP", 0.01)
    p = prepare_state("A", **KW)
    hist = p.metadata["minimisation"]
    _check_search(hist)
    k = hist["result"].index("above")
    assert k >= 1 and set(hist["result"][:k]) == {"below"}
    np.testing.assert_allclose(np.diff(hist["phi"][:k + 1]), 0.01, rtol=1e-9)
    assert equilibrium_report(p).is_equilibrium(1e-4)


@pytest.mark.parametrize("bad", ["minimise", "", None, 1, "Minimisation"])
def test_bad_assembly_protocol_is_refused(bad):
    with pytest.raises(InputError, match="assembly_protocol"):
        prepare_state("A", **{**KW, "assembly_protocol": bad})


@pytest.mark.parametrize("state", ["B", "D"])
def test_minimisation_is_for_frictionless_assemblies(state):
    with pytest.raises(InputError, match="assembly_protocol 'minimisation'.*states A and C"):
        prepare_state(state, **KW)
