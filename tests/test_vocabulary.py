"""One vocabulary: the JSON of `moduli`, `stability`, `report` and the triaxial summary name the
shared quantities only as the glossary of docs/concepts.md does; files and records written
under the former names are read under the new ones; every deprecated option spelling works
and says so once; every command reading a packing takes the reader options of `convert`
(a LAMMPS dump with its pair forces gives the moduli of `convert` then `moduli`)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import h5py
import numpy as np
import pytest

from quasistatic import io
from quasistatic.classify import REFERENCE_PATH, ReferenceTable, classify
from quasistatic.cli import build_parser, main
from quasistatic.lattices import lattice
from quasistatic.md.comparison import compare_triaxial
from quasistatic.md.triaxial import LOADING, triaxial_summary
from quasistatic.vocabulary import FORMER_NAMES

DOCS = Path(__file__).resolve().parent.parent / "docs"
DATA = Path(__file__).parent / "data"
FRICTIONLESS = "hertz-mindlin:E=70e9,nu=0.3,mu=0"


# -- the glossary ------------------------------------------------------------------------------------
def glossary() -> tuple[set, set]:
    """(the one names, the former names) of the glossary table of docs/concepts.md."""
    text = (DOCS / "concepts.md").read_text(encoding="utf-8")
    section = text.split("\n## Glossary\n", 1)[1].split("\n## ", 1)[0]
    names, former = set(), set()
    for line in section.splitlines():
        if not line.startswith("| ") or line.startswith("| quantity"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        assert len(cells) == 6, f"glossary row of {len(cells)} cells: {line}"
        names |= set(re.findall(r"`([^`]+)`", cells[2]))
        former |= set(re.findall(r"`([^`]+)`", cells[5]))
    assert names and former
    return names, former


NAMES, FORMER = glossary()


def _tokens(key: str) -> tuple:
    return tuple(key.split("_"))


def _contains(key: str, part: str) -> bool:
    k, p = _tokens(key), _tokens(part)
    return any(k[i:i + len(p)] == p for i in range(len(k) - len(p) + 1))


#: former names that are part of no glossary name: no key may contain them (phi, zstar, x0 ...)
FRAGMENTS = {f for f in FORMER if not any(_contains(n, f) for n in NAMES)}


def keys(obj, where="") -> list[tuple[str, str]]:
    """Every (key, path) of the dicts nested in ``obj``."""
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.append((k, f"{where}/{k}"))
            out += keys(v, f"{where}/{k}")
    elif isinstance(obj, list):
        for v in obj:
            out += keys(v, f"{where}[]")
    return out


def assert_glossary_names(obj, required=()) -> None:
    """No key of ``obj`` is a former name or holds one that no glossary name holds; the
    ``required`` quantities are there, under glossary names."""
    bad = [path for k, path in keys(obj) if k in FORMER or any(_contains(k, f) for f in FRAGMENTS)]
    assert not bad, f"keys under former names: {bad}"
    present = {k for k, _ in keys(obj)}
    assert set(required) <= NAMES, sorted(set(required) - NAMES)
    assert set(required) <= present, sorted(set(required) - present)


def test_glossary_covers_the_former_names_of_the_readers():
    assert {"packing_fraction", "coordination_backbone", "rattler_fraction", "friction_angle_peak_deg",
            "friction_angle_critical_deg", "n_particles"} <= NAMES
    assert {"phi", "zstar", "z_backbone", "solid_fraction", "x0", "phi_peak_deg"} <= FORMER
    for old, new in FORMER_NAMES.items():  # every renaming of the readers lands on a glossary name
        assert any(_contains(new, n) for n in NAMES), (old, new)
    for old in FORMER - {"n", "n_grains"}:  # the counts of grains are renamed where they were (not in files)
        assert old in FORMER_NAMES, old


@pytest.fixture(scope="module")
def lattice_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("vocab") / "fcc.h5"
    io.save(path, lattice("fcc", cells=2, diameter=1e-3, overlap=1e-4))
    return path


def _json(argv, capsys) -> dict:
    capsys.readouterr()
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_moduli_json_uses_the_glossary(lattice_file, capsys):
    d = _json(["moduli", str(lattice_file), "--json"], capsys)
    assert_glossary_names(d, ("n_particles", "n_contacts", "packing_fraction", "coordination", "coordination_backbone",
                              "rattler_fraction", "pressure", "bulk_modulus", "shear_modulus", "wave_speed_p",
                              "wave_speed_s", "density", "force_residual"))


def test_stability_json_uses_the_glossary(lattice_file, capsys):
    d = _json(["stability", str(lattice_file), "--law", FRICTIONLESS, "--json"], capsys)
    assert d["isostaticity"] is not None  # frictionless: the isostaticity check is there too
    assert_glossary_names(d, ("n_particles", "n_contacts", "coordination_backbone", "force_residual"))


def test_report_json_uses_the_glossary(lattice_file, tmp_path, capsys):
    folder = tmp_path / "study"
    folder.mkdir()
    (folder / "fcc.h5").write_bytes(lattice_file.read_bytes())
    assert main(["report", str(folder), "--quiet"]) == 0  # (an FCC lattice is no A-D state: a warning)
    d = json.loads((folder / "report.json").read_text())
    assert_glossary_names(d, ("n_particles", "pressure", "packing_fraction", "coordination_backbone",
                              "rattler_fraction", "bulk_modulus", "shear_modulus", "wave_speed_p", "wave_speed_s",
                              "n2", "n4", "force_residual"))


def _record(end=0.4, h=1e-4) -> dict:
    e = np.arange(0.0, end + h / 2, h)
    n = e.size
    return {"kind": np.full(n, LOADING), "step": np.arange(n), "eps_a": e, "eps_v": -0.05 * np.tanh(e / 0.05),
            "q_p": 1.0 + 0.3 * np.exp(-((e - 0.05) / 0.02) ** 2), "packing_fraction": 0.62 - 0.02 * e,
            "coordination_backbone": np.full(n, 4.5), "n2": np.full(n, 0.36), "n4": np.full(n, 0.22),
            "s1_p": np.ones(n), "s2_p": np.ones(n)}


def test_triaxial_summary_and_report_use_the_glossary():
    sm = triaxial_summary(_record())
    assert "critical" in sm
    assert_glossary_names(sm, ("q_peak_p", "friction_angle_peak_deg", "friction_angle_critical_deg", "eps_v_max",
                               "packing_fraction", "coordination_backbone", "n2", "n4"))
    assert_glossary_names(compare_triaxial({"A1": _record(), "D1": _record()}),
                          ("friction_angle_peak_deg", "friction_angle_critical_deg", "packing_fraction",
                           "coordination_backbone"))


# -- files and records of earlier versions ---------------------------------------------------------------
def _as_version_1(path: Path, metadata: dict, log: dict, results: dict) -> None:
    """Rewrite ``path`` as a schema-1 file would hold it: the former names."""
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = 1
        f["packing"].attrs["metadata"] = json.dumps(metadata)
        del f["log"]
        for k, v in log.items():
            f.create_dataset(f"log/{k}", data=v)
        for k, v in results.items():
            f["results"][k].attrs["json"] = json.dumps(v)


def test_files_of_schema_1_are_read_under_the_new_names(tmp_path, capsys):
    rec = _record()
    old_log = {{"packing_fraction": "phi", "coordination_backbone": "zstar", "n2": "n3_2", "n4": "n3_4"}.get(k, k): v
               for k, v in rec.items()}
    old_meta = {"made_by": "quasistatic.md.triaxial_compression", "phi": 0.62, "z": 4.9, "zstar": 4.5,
                "rattler_fraction": 0.1, "eps_a": 0.4, "residuals": {"force": 1e-5}}
    old_results = {"triaxial": {"summary": {"phi_peak_deg": 30.0, "phi_initial": 0.62, "ev_max": 0.01,
                                            "critical": {"phi_deg": 20.0, "solid_fraction": 0.6, "zstar": 4.5,
                                                         "n3_2": 0.36}}},
                   "moduli": {"eps_a": [0.0], "B": [1e8], "G": [5e7], "C11": [2e8]}}
    path = tmp_path / "old.h5"
    io.save(path, lattice("fcc", cells=2), log={"x": [0.0]}, results={k: {} for k in old_results})
    _as_version_1(path, old_meta, old_log, old_results)

    meta = io.load(path).metadata
    assert meta["packing_fraction"] == 0.62 and meta["coordination"] == 4.9 and meta["coordination_backbone"] == 4.5
    assert not {"phi", "z", "zstar"} & set(meta)
    log = io.load_log(path)
    assert set(log) == set(rec) and np.array_equal(log["coordination_backbone"], rec["coordination_backbone"])
    res = io.load_results(path)
    sm = res["triaxial"]["summary"]
    assert sm["friction_angle_peak_deg"] == 30.0 and sm["packing_fraction_initial"] == 0.62 and sm["eps_v_max"] == 0.01
    assert sm["critical"] == {"friction_angle_critical_deg": 20.0, "packing_fraction": 0.6,
                              "coordination_backbone": 4.5, "n2": 0.36}
    assert res["moduli"]["bulk_modulus"] == [1e8] and res["moduli"]["shear_modulus"] == [5e7]
    # and the commands work on it as on a new file
    d = _json(["triaxial-report", str(path), "--json"], capsys)
    assert d["samples"]["old"]["packing_fraction_initial"] == pytest.approx(0.62)
    # user metadata of an old file is left as it is; files of today are never renamed
    with h5py.File(path, "r+") as f:
        f["packing"].attrs["metadata"] = json.dumps({"phi": "mine", "z": 1})
    assert io.load(path).metadata == {"phi": "mine", "z": 1}
    new = tmp_path / "new.h5"
    io.save(new, lattice("fcc", cells=2), log={"phi": [1.0]}, results={"r": {"zstar": 1}})
    assert set(io.load_log(new)) == {"phi"} and io.load_results(new) == {"r": {"zstar": 1}}


def test_checkpoints_of_earlier_versions_resume_under_the_new_names():
    from quasistatic.md.protocol import _current_names

    old_state = lattice("fcc", cells=2)
    old_state = old_state.__class__(old_state.positions, old_state.radii, old_state.box, old_state.material,
                                    {"made_by": "quasistatic.md.compress_isotropic", "phi": 0.7, "zstar": 12.0})
    st = _current_names({"meta": {"compress": [1e5], "start_phi": 0.64}, "log": {"phi": [0.6], "step": [1]},
                         "results": {"packing_0": old_state, "H0": np.ones(3)}, "phase": 2})
    assert st["meta"] == {"compress": [1e5], "start_packing_fraction": 0.64}
    assert set(st["log"]) == {"packing_fraction", "step"} and st["phase"] == 2
    assert st["results"]["packing_0"].metadata == {"made_by": "quasistatic.md.compress_isotropic",
                                                   "packing_fraction": 0.7, "coordination_backbone": 12.0}
    np.testing.assert_array_equal(st["results"]["packing_0"].positions, old_state.positions)


def test_reference_table_reads_the_former_columns_and_writes_the_new_ones():
    raw = json.loads(REFERENCE_PATH.read_text())
    shipped = ReferenceTable.load()
    d = shipped.to_dict()
    assert set(d["samples"][0]) == {"state", "seed", "n_particles", "pressure", "packing_fraction",
                                    "coordination_backbone", "rattler_fraction", "bulk_modulus", "shear_modulus",
                                    "wave_speed_p", "wave_speed_s", "density"}
    again = ReferenceTable.from_dict({**raw, "samples": d["samples"]})
    for c, v in shipped.columns.items():
        np.testing.assert_array_equal(again[c], v)
    # a measurement under the former keys is the same measurement
    k = 0
    new = {q: float(shipped[q][k]) for q in ("packing_fraction", "pressure", "coordination_backbone", "wave_speed_p",
                                            "wave_speed_s", "density")}
    former = {"phi": new["packing_fraction"], "zstar": new["coordination_backbone"], "vp": new["wave_speed_p"],
              "vs": new["wave_speed_s"], "pressure": new["pressure"], "density": new["density"]}
    assert classify(former, table=shipped).to_dict() == classify(new, table=shipped).to_dict()


# -- deprecated spellings ------------------------------------------------------------------------------
#: (command line with the former spelling, the same with today's): the parsed arguments agree
DEPRECATED = [
    (["study", "--n", "20", "--out", "DIR"], ["study", "--n", "20", "-o", "DIR"]),
    (["report", "DIR", "--out", "r.md"], ["report", "DIR", "-o", "r.md"]),
    (["demo", "--out", "DIR"], ["demo", "-o", "DIR"]),
    (["prepare", "--inertia", "2e-3", "-o", "x.h5"], ["prepare", "--inertia-number", "2e-3", "-o", "x.h5"]),
    (["compress", "IN", "--pressures", "1e5", "--inertia", "2e-3", "-o", "x.h5"],
     ["compress", "IN", "--pressures", "1e5", "--inertia-number", "2e-3", "-o", "x.h5"]),
    (["check-tangent", "IN", "--inertia", "2e-3"], ["check-tangent", "IN", "--inertia-number", "2e-3"]),
    (["moduli", "IN", "--tolerance", "1e-8"], ["moduli", "IN", "--cg-tolerance", "1e-8"]),
    (["info", "IN", "--tolerance", "1e-3"], ["info", "IN", "--equilibrium-tolerance", "1e-3"]),
    (["info", "IN", "--frame", "-1"], ["info", "IN", "--index", "-1"]),
    (["convert", "IN", "--frame", "0", "--tolerance", "1e-3", "-o", "x.h5"],
     ["convert", "IN", "--index", "0", "--equilibrium-tolerance", "1e-3", "-o", "x.h5"]),
]


def _deprecation_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if "is deprecated" in line]


@pytest.mark.parametrize("old, new", DEPRECATED, ids=[" ".join(o[:1] + [w for w in o if w.startswith("--")][-1:])
                                                     for o, _ in DEPRECATED])
def test_deprecated_spelling_parses_as_the_new_one_and_says_so_once(old, new, capsys):
    def parsed(argv):
        return {k: v for k, v in vars(build_parser().parse_args(argv)).items() if k != "func"}

    assert parsed(old) == parsed(new)
    err = capsys.readouterr().err
    formers = [w for w in old if w not in new and w.startswith("--")]
    lines = _deprecation_lines(err)
    assert len(lines) == len(formers), err
    for w, line in zip(formers, lines):
        today = new[old.index(w)]
        assert line.startswith(f"quasistatic {old[0]}: warning: {w} is deprecated") and today in line, line
    build_parser().parse_args(new)
    assert not _deprecation_lines(capsys.readouterr().err)
    # given twice, still said once
    twice = old + [formers[0], old[old.index(formers[0]) + 1]]
    build_parser().parse_args(twice)
    assert len(_deprecation_lines(capsys.readouterr().err)) == len(formers)


def test_former_spellings_are_in_no_help_or_error(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for old, new in DEPRECATED:
        text = sub.choices[old[0]].format_help()
        for w in (w for w in old if w not in new and w.startswith("--")):
            assert not re.search(rf"{w}\b(?!-)", text), (old[0], w)
    with pytest.raises(SystemExit):  # argparse's own errors exit from the parser
        main(["study", "--n", "20"])
    assert capsys.readouterr().err.strip().endswith("the following arguments are required: -o/--output")


def test_every_deprecated_spelling_is_tested():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    declared = {(name, o) for name, p in sub.choices.items() for a in p._actions for o in getattr(a, "deprecated", ())}
    tested = {(old[0], w) for old, new in DEPRECATED for w in old if w not in new and w.startswith("--")}
    assert declared == tested


def _run(argv, capsys) -> tuple[str, str]:
    capsys.readouterr()
    assert main(argv) == 0
    got = capsys.readouterr()
    return got.out, got.err


def test_deprecated_spellings_run(lattice_file, tmp_path, capsys):
    """The former spellings of the commands that run in a moment give today's output, with one
    deprecation line on stderr."""
    f = str(lattice_file)
    for old, new in ((["moduli", f, "--tolerance", "1e-8", "--json"], ["moduli", f, "--cg-tolerance", "1e-8", "--json"]),
                     (["info", f, "--tolerance", "1e-3"], ["info", f, "--equilibrium-tolerance", "1e-3"]),
                     (["info", str(DATA / "hm_compress.dump"), "--frame", "2", "--json"],
                      ["info", str(DATA / "hm_compress.dump"), "--index", "2", "--json"])):
        out_old, err_old = _run(old, capsys)
        out_new, err_new = _run(new, capsys)
        if "--json" in old and old[0] == "moduli":
            a, b = json.loads(out_old), json.loads(out_new)
            for d in (a, b):
                d["solver"].pop("timings_s")
            assert a == b
        else:
            assert out_old == out_new
        assert len(_deprecation_lines(err_old)) == 1 and not _deprecation_lines(err_new)
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    _, err = _run(["convert", f, "--tolerance", "1e-3", "-o", str(a)], capsys)
    assert len(_deprecation_lines(err)) == 1
    _run(["convert", f, "--equilibrium-tolerance", "1e-3", "-o", str(b)], capsys)
    assert io.load_results(a) == io.load_results(b)
    folder = tmp_path / "study"
    folder.mkdir()
    (folder / "fcc.h5").write_bytes(lattice_file.read_bytes())
    _, err = _run(["report", str(folder), "--quiet", "--out", str(tmp_path / "r.md")], capsys)
    assert len(_deprecation_lines(err)) == 1 and (tmp_path / "r.md").is_file() and (tmp_path / "r.json").is_file()
    # a study whose file is there already: found, not recomputed (no MD)
    (folder / "A_seed1.h5").write_bytes(lattice_file.read_bytes())
    study = ["study", "--n", "20", "--seeds", "1", "--states", "A", "--pressures", "1e4", "--quiet"]
    out, err = _run([*study, "--out", str(folder)], capsys)
    assert len(_deprecation_lines(err)) == 1 and out == _run([*study, "-o", str(folder)], capsys)[0]
    assert out.startswith("1 file(s) in")


# -- the reader options of every command -------------------------------------------------------------------
def test_moduli_of_a_lammps_dump_with_its_forces_are_those_of_convert_then_moduli(tmp_path, capsys):
    dump, local = str(DATA / "hm.dump"), str(DATA / "hm.local")
    direct = _json(["moduli", dump, "--forces", local, "--json"], capsys)
    h5 = tmp_path / "hm.h5"
    capsys.readouterr()
    assert main(["convert", dump, "--forces", local, "-o", str(h5)]) == 0
    converted = _json(["moduli", str(h5), "--json"], capsys)
    for d in (direct, converted):
        d["solver"].pop("timings_s")
        d.pop("file")
    # the same law, its source told: the defaults for the dump, the file for what convert wrote
    laws = [{k: v["value"] for k, v in d.pop("law")["parameters"].items()} for d in (direct, converted)]
    assert laws[0] == laws[1]
    assert direct == converted  # to the last bit
    assert direct["n_particles"] == 216 and direct["coordination_backbone"] > 4


def test_a_frictional_packing_without_its_forces_is_refused_naming_them(capsys):
    capsys.readouterr()
    assert main(["moduli", str(DATA / "hm.dump")]) == 2
    err = capsys.readouterr().err
    assert "far from equilibrium" in err and "tangential contact forces were not given" in err and "--forces" in err
    # a frictionless reading of the same geometry carries no tangential forces to miss
    main(["moduli", str(DATA / "hm.dump"), "--law", FRICTIONLESS])
    assert "tangential contact forces" not in capsys.readouterr().err


def test_every_command_reading_a_packing_takes_the_reader_options_of_convert():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")

    def options(p):
        return {o for a in p._actions for o in a.option_strings if o not in getattr(a, "deprecated", ())}

    reader = options(sub.choices["convert"]) - {"-h", "--help", "--traceback", "-o", "--output", "--to", "--json",
                                                "--equilibrium-tolerance"}
    assert {"--format", "--units", "--box", "--law", "--density", "--index", "--timestep", "--radius", "--forces",
            "--forces-format", "--columns", "--force-on"} == reader
    readers = [name for name, p in sub.choices.items() if any(a.dest == "file" for a in p._actions)]
    assert set(readers) == {"compress", "triaxial", "check-tangent", "moduli", "stability", "network", "texture",
                            "classify", "convert", "info", "tile"}
    for name in readers:
        assert reader <= options(sub.choices[name]), (name, sorted(reader - options(sub.choices[name])))


def test_reader_options_reach_the_analysis(lattice_file, capsys):
    """--law of the reader options changes the law of the packing a command analyses."""
    base = _json(["moduli", str(lattice_file), "--json"], capsys)
    soft = _json(["moduli", str(lattice_file), "--law", "hertz-mindlin:E=7e9,nu=0.3,mu=0.3", "--json"], capsys)
    assert soft["bulk_modulus"] < base["bulk_modulus"]
    net = _json(["network", str(lattice_file), "--law", FRICTIONLESS, "--json"], capsys)
    assert net["frictionless"] is True and net["n_particles"] == 32


def test_a_packing_of_ours_out_of_balance_is_not_told_to_give_forces(tmp_path, capsys):
    """A toolkit file (here a shaken lattice) has no force file to give: the hint is for other codes' files."""
    import numpy as np

    from quasistatic import io
    from quasistatic.lattices import lattice

    p = lattice("fcc", 2, 1e-3, 1e-4)
    rng = np.random.default_rng(0)
    shaken = p.__class__(p.positions + 2e-6 * rng.standard_normal(p.positions.shape), p.radii, p.box, p.material,
                         metadata=dict(p.metadata))
    f = tmp_path / "shaken.h5"
    io.save(f, shaken)
    capsys.readouterr()
    assert main(["moduli", str(f)]) == 2
    err = capsys.readouterr().err
    assert "far from equilibrium" in err and "--forces" not in err and "--allow-unbalanced" in err
