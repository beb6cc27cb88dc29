"""State classification (quasistatic.classify): the shipped reference table, held-out samples,
z* from the wave speeds against the reported uncertainty, synthetic checks and bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from quasistatic.classify import (
    OUTLIER_P,
    REFERENCE_PATH,
    STATES,
    Classification,
    ExtrapolationWarning,
    ReferenceTable,
    SpeedModel,
    classify,
    leave_one_seed_out,
)
from quasistatic.errors import InputError

E_GLASS = 70e9


@pytest.fixture(scope="module")
def shipped():
    return ReferenceTable.load()


@pytest.fixture(scope="module")
def cv(shipped):
    return leave_one_seed_out(shipped)


# -- synthetic table with a known model ---------------------------------------------------------------
TRUE = {"A": (0.637, 6.0), "B": (0.625, 5.8), "C": (0.635, 4.6), "D": (0.586, 4.6)}
COEF_G = (-6.0, 0.9, 2.0)  # ln g = c0 + c_z z* + c_phi phi
COEF_B = (-4.0, 0.3, 3.0)


def synthetic_table(seeds=range(1, 7), noise=0.01, spread=(0.002, 0.04), rng=0, pressures=(1e4,)):
    rng = np.random.default_rng(rng)
    cols = {c: [] for c in ("state", "seed", "n_particles", "pressure", "packing_fraction", "coordination_backbone",
                            "rattler_fraction", "bulk_modulus", "shear_modulus", "wave_speed_p", "wave_speed_s",
                            "density")}
    for p in pressures:
        for s in STATES:
            for seed in seeds:
                phi = TRUE[s][0] + spread[0] * rng.normal()
                z = TRUE[s][1] + spread[1] * rng.normal()
                sc = E_GLASS ** (2 / 3) * p ** (1 / 3)
                g = math.exp(COEF_G[0] + COEF_G[1] * z + COEF_G[2] * phi + noise * rng.normal()) * sc
                b = math.exp(COEF_B[0] + COEF_B[1] * z + COEF_B[2] * phi + noise * rng.normal()) * sc
                rho = 2500 * phi
                for c, v in zip(cols, (s, seed, 500, p, phi, z, 0.05, b, g, math.sqrt((b + 4 * g / 3) / rho),
                                       math.sqrt(g / rho), rho)):
                    cols[c].append(v)
    return ReferenceTable(cols, {"young": E_GLASS, "poisson": 0.3, "solid_density": 2500.0}, {"synthetic": True})


def test_speed_model_recovers_a_known_model():
    t = synthetic_table(noise=0.005, seeds=range(1, 21))
    m = SpeedModel.fit(t)
    assert m.terms == ("1", "coordination_backbone", "packing_fraction")
    np.testing.assert_allclose(m.coef[1], [COEF_G[1], COEF_B[1]], atol=0.05)
    np.testing.assert_allclose(m.rmse, 0.005, rtol=0.3)
    # a noise-free measurement from the fitted model is inverted exactly
    g, b = m.predict(5.3, 0.62, 1e4)
    z, s = m.infer_coordination_backbone(0.62, 1e4, float(g), float(b))
    assert z == pytest.approx(5.3, abs=1e-9)
    # σ_ẑ from the residuals: noise 0.005 on ln g with c_z = 0.9 alone would give ≈ 0.0056
    assert 0.002 < s < 0.01


def test_inferred_zstar_error_matches_reported_sigma_on_fresh_synthetic_samples():
    t = synthetic_table(noise=0.02, seeds=range(1, 11), rng=1)
    m = SpeedModel.fit(t)
    fresh = synthetic_table(noise=0.02, seeds=range(100, 140), rng=2)
    z = np.array([m.infer_coordination_backbone(fresh["packing_fraction"][k], 1e4, fresh["shear_modulus"][k],
                                                fresh["bulk_modulus"][k])
                  for k in range(len(fresh))])
    zscore = (z[:, 0] - fresh["coordination_backbone"]) / z[:, 1]
    assert 0.7 < np.sqrt(np.mean(zscore**2)) < 1.4


def test_centroid_gets_its_label_and_outlier_is_flagged():
    t = synthetic_table()
    for s in STATES:
        m = t["state"] == s
        c = classify({"packing_fraction": t["packing_fraction"][m].mean(),
                      "coordination_backbone": t["coordination_backbone"][m].mean(), "pressure": 1e4}, table=t)
        assert c.label == s and c.route == "phi-z"
        assert c.distances[s] == pytest.approx(0.0, abs=1e-9)
        assert c.confidence > 0.99 and not c.outlier
    far = classify({"packing_fraction": 0.55, "coordination_backbone": 3.6, "pressure": 1e4}, table=t)
    assert far.outlier and far.p_value < OUTLIER_P and "outlier" in far.flags
    assert min(far.distances.values()) > 5


def test_speeds_route_on_synthetic_measurement():
    t = synthetic_table()
    m = SpeedModel.fit(t)
    g, b = m.predict(4.6, 0.635, 1e4)  # a C-like sample measured through its wave speeds
    rho = 2500 * 0.635
    meas = {"packing_fraction": 0.635, "pressure": 1e4, "wave_speed_p": math.sqrt((b + 4 * g / 3) / rho),
            "wave_speed_s": math.sqrt(g / rho)}
    c = classify(meas, table=t)
    assert c.route == "speeds" and c.label == "C" and c.coordination_backbone is None
    assert c.coordination_backbone_inferred == pytest.approx(4.6, abs=1e-6)
    with pytest.raises(InputError, match="needs z"):
        classify(meas, table=t, route="phi-z")


def test_pressure_far_outside_the_table_warns_and_flags():
    t = synthetic_table()
    with pytest.warns(ExtrapolationWarning, match="outside the reference table"):
        c = classify({"packing_fraction": 0.637, "coordination_backbone": 6.0, "pressure": 1e7}, table=t)
    assert "pressure_extrapolation" in c.flags


def test_two_pressure_levels_use_a_pressure_term_and_flag_off_level_pressures():
    t = synthetic_table(pressures=(1e4, 1e5))
    assert SpeedModel.fit(t).terms == ("1", "coordination_backbone", "packing_fraction", "log10P")
    np.testing.assert_allclose(t.pressure_levels, [1e4, 1e5])
    c = classify({"packing_fraction": 0.637, "coordination_backbone": 6.0, "pressure": 1e5}, table=t)
    assert c.reference_pressure == pytest.approx(1e5) and not c.flags
    c = classify({"packing_fraction": 0.637, "coordination_backbone": 6.0, "pressure": 3.2e4}, table=t)
    assert "pressure_off_level" in c.flags and c.label == "A"


@pytest.mark.parametrize("meas, match", [
    ({"coordination_backbone": 6.0, "pressure": 1e4}, "needs 'packing_fraction' and 'pressure'"),
    ({"packing_fraction": 0.63, "pressure": 1e4}, "needs 'coordination_backbone' or the wave speeds"),
    ({"packing_fraction": 0.63, "pressure": -1.0, "coordination_backbone": 6}, "pressure must be finite and positive"),
    ({"packing_fraction": 0.63, "pressure": 1e4, "wave_speed_p": 300.0}, "both 'wave_speed_p' and 'wave_speed_s'"),
    ({"packing_fraction": 0.63, "pressure": 1e4, "wave_speed_p": 100.0, "wave_speed_s": 100.0},
     "negative bulk modulus"),
    ({"packing_fraction": 0.63, "pressure": 1e4, "coordination_backbone": float("nan")},
     "coordination_backbone must be finite"),
    ({"packing_fraction": 0.9, "pressure": 1e4, "coordination_backbone": 6}, "is not that of a sphere packing"),
    ({"packing_fraction": 0.63, "pressure": 1e4, "coordination_backbone": 6, "Vp": 1}, "unknown keys"),
])
def test_bad_measurements(meas, match):
    with pytest.raises(InputError, match=match):
        classify(meas, table=synthetic_table())


def test_bad_route_and_object():
    with pytest.raises(InputError, match="route must be"):
        classify({"packing_fraction": 0.63, "pressure": 1e4, "coordination_backbone": 6}, table=synthetic_table(),
                 route="fast")
    with pytest.raises(InputError, match="expected a Packing"):
        classify([0.63, 6.0], table=synthetic_table())


def test_elastic_result_without_moduli_is_refused():
    import dataclasses

    from quasistatic.elasticity import elastic_tensor
    from quasistatic.lattices import lattice

    res = elastic_tensor(lattice("fcc", cells=2))
    bad = dataclasses.replace(res, shear_modulus=float("nan"))
    with pytest.raises(InputError, match="no usable moduli"):
        classify(bad, table=synthetic_table())


def test_table_errors(tmp_path):
    with pytest.raises(InputError, match="no reference table"):
        ReferenceTable.load(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(InputError, match="not a JSON"):
        ReferenceTable.load(tmp_path / "bad.json")
    d = synthetic_table().to_dict()
    d["samples"][0]["state"] = "E"
    with pytest.raises(InputError, match="unknown states"):
        ReferenceTable.from_dict(d)


# -- the shipped table ----------------------------------------------------------------------------------
def test_shipped_table_has_provenance_and_enough_samples(shipped):
    raw = json.loads(REFERENCE_PATH.read_text())
    prov = raw["provenance"]
    for k in ("script", "command", "n", "seeds", "pressures_target", "quasistatic_version", "git_commit", "date"):
        assert k in prov, k
    lvl = shipped.level_mask(1e4)
    for s in STATES:
        assert np.sum((shipped["state"] == s) & lvl) >= 3, s
    assert np.all(shipped["n_particles"] == prov["n"])


def test_shipped_states_are_ordered_as_the_recipes_say(shipped):
    """A dense and coordinated, C dense and poorly coordinated, D loose (docs/science.md §3)."""
    t = shipped.select(shipped.level_mask(1e4))
    mean = {s: (t["packing_fraction"][t["state"] == s].mean(), t["coordination_backbone"][t["state"] == s].mean())
            for s in STATES}
    assert mean["A"][1] > mean["B"][1] > mean["C"][1] + 0.5
    assert mean["A"][1] > mean["D"][1] + 0.5
    assert mean["A"][0] > mean["D"][0] + 0.01 and mean["C"][0] > mean["D"][0] + 0.01


def test_shipped_centroids_get_their_labels(shipped):
    t = shipped.select(shipped.level_mask(1e4))
    for s in STATES:
        m = t["state"] == s
        c = classify({"packing_fraction": t["packing_fraction"][m].mean(),
                      "coordination_backbone": t["coordination_backbone"][m].mean(), "pressure": 1e4}, table=shipped)
        assert c.label == s and c.distances[s] < 1e-9


def test_held_out_seed_is_labelled_correctly(shipped):
    """The highest seed is removed from the table; its samples are classified by both routes.

    Φ and z* separate the four states (leave-one-seed-out accuracy 1.0): every label must be
    right.  From the wave speeds alone A and B are close (z* 6.05 against 5.77, which the speed
    model infers to ±0.06): the speeds route must be right, or, where it is not, confuse only A
    with B and say so by a confidence below 1/2 (the runner-up's distance within 10 %)."""
    seed = max(shipped.seeds)
    train = shipped.without_seeds(seed)
    assert len(train) < len(shipped)
    held = np.flatnonzero(shipped["seed"] == seed)
    assert held.size >= 4
    for k in held:
        m = {c: shipped[c][k] for c in ("packing_fraction", "pressure", "coordination_backbone", "bulk_modulus",
                                        "shear_modulus")}
        c = classify(m, table=train, route="both")
        assert c.label == shipped["state"][k], c
        assert c.alternative.route == "speeds"
        # what an experiment gives: phi, P, V_P, V_S and the density, no z*
        lab = {"packing_fraction": m["packing_fraction"], "pressure": m["pressure"],
               "wave_speed_p": shipped["wave_speed_p"][k], "wave_speed_s": shipped["wave_speed_s"][k],
               "density": shipped["density"][k]}
        e = classify(lab, table=train)
        assert e.route == "speeds" and e.coordination_backbone is None, e
        truth = shipped["state"][k]
        if e.label != truth:
            assert {e.label, truth} == {"A", "B"} and e.confidence < 0.5, e
            assert e.distances[truth] <= 1.1 * e.distances[e.label], e
        assert e.coordination_backbone_inferred == pytest.approx(c.alternative.coordination_backbone_inferred, abs=1e-6)


def test_leave_one_seed_out_accuracy(cv, shipped):
    assert len(cv.rows) == len(shipped)
    assert cv.accuracy_phi_z >= 0.9, cv
    assert cv.accuracy_speeds >= 0.75, cv


def test_zstar_from_speeds_error_is_what_the_method_reports(cv):
    """Held-out error of ẑ against the reported σ_ẑ: calibrated within a factor 2, and small
    enough to separate the coordinated (A, B) from the poorly coordinated (C, D) states."""
    assert 0.5 < cv.coordination_backbone_z_rms < 2.0, cv
    assert cv.coverage_2sigma >= 0.75, cv
    assert cv.coordination_backbone_rmse < 0.35, cv


def test_classify_a_packing_and_the_cli(tmp_path, capsys, shipped):
    """A real (FCC) packing: z* = 12 resembles none of the states."""
    from quasistatic.cli import main
    from quasistatic.io import save
    from quasistatic.lattices import lattice

    pk = lattice("fcc", cells=2)
    with pytest.warns(ExtrapolationWarning):
        c = classify(pk, table=shipped)
    assert isinstance(c, Classification) and c.outlier and c.alternative is not None
    json.dumps(c.to_dict())
    assert c.label in repr(c)
    f = tmp_path / "fcc.h5"
    save(f, pk)
    # the CLI shows the library's warnings as one line each on stderr
    assert main(["classify", str(f), "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["outlier"] is True and out["alternative"]["route"] == "speeds"
    assert "quasistatic classify: warning: classify: z* inferred from the wave speeds" in cap.err
    assert main(["classify", str(f), "--route", "phi-z"]) == 0
    cap = capsys.readouterr()
    assert "route phi-z" in cap.out and "warning: classify:" in cap.err
