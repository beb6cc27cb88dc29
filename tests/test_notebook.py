"""Notebook-friendly results and self-describing outputs: the results' ``_repr_html_``
tables (balanced tags, the numbers and their units), the ``units`` map of every ``--json``
output (one table, quasistatic.units) and the ``units`` attribute of the HDF5 datasets."""

from __future__ import annotations

import json
from html.parser import HTMLParser

import h5py
import pytest

import quasistatic as q
from quasistatic import io
from quasistatic.cli import main
from quasistatic.equilibrium import equilibrium_report
from quasistatic.lattices import lattice
from quasistatic.static import static_system
from quasistatic.units import UNITS, html_table, units_of

VOID = {"br", "hr", "img", "meta", "input", "col"}


class _Balance(HTMLParser):
    def __init__(self):
        super().__init__()
        self.stack, self.text = [], []

    def handle_starttag(self, tag, attrs):
        if tag not in VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, f"</{tag}> closes {self.stack[-1:] or 'nothing'}"
        self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def _checked(markup: str) -> str:
    """The text of ``markup`` once its tags are found balanced (one <table>)."""
    p = _Balance()
    p.feed(markup)
    p.close()
    assert p.stack == [] and markup.count("<table>") == 1 and markup.count("</table>") == 1
    return " ".join(p.text)


@pytest.fixture(scope="module")
def fcc():
    return lattice("fcc", 2, 1e-3, 1e-4)


def test_html_tables_of_the_results(fcc):
    st = static_system(fcc)
    res = q.elastic_tensor(st)
    text = _checked(res._repr_html_())
    assert f"{res.bulk_modulus:.6g}" in text and f"{res.wave_speed_p:.6g}" in text and "Pa" in text and "m/s" in text
    stab = q.stability(st)
    text = _checked(stab._repr_html_())
    assert stab.verdict in text and f"{stab.lowest_eigenvalue:.6g}" in text and "N/m" in text
    tex = q.texture(st)
    text = _checked(tex._repr_html_())
    assert f"{tex.n2:.6g}" in text and str(tex.n_contacts) in text
    eq = equilibrium_report(st)
    text = _checked(eq._repr_html_())
    assert f"{eq.pressure:.6g}" in text and f"{eq.mean_normal_force:.6g}" in text and " N " in f" {text} "
    text = _checked(st._repr_html_())
    assert str(fcc.n) in text and str(len(st.contacts)) in text


@pytest.mark.filterwarnings("ignore::quasistatic.classify.ExtrapolationWarning")  # an fcc lattice is no A-D state
def test_html_table_of_a_classification(fcc):
    c = q.classify(q.elastic_tensor(fcc))
    text = _checked(c._repr_html_())
    assert c.label in text and f"{c.confidence:.6g}" in text and f"{c.pressure:.6g}" in text


def test_html_table_escapes_and_triaxial_result():
    from quasistatic.md.triaxial import TriaxialResult

    markup = html_table("a <b> title", [("x < y", 1.0, "pressure")])
    assert "&lt;b&gt;" in markup and "x &lt; y" in markup and _checked(markup).split()[-2:] == ["1", "Pa"]
    res = TriaxialResult({}, [], [], [], {"q_peak_p": 1.25, "eps_peak": 0.05, "friction_angle_peak_deg": 31.0},
                         {"pressure": 1e5, "to": 0.3, "protocol_changes": ["hold at eps_a = 0.1: ..."]})
    text = _checked(res._repr_html_())
    assert "1.25" in text and "31" in text and "100000" in text and "deg" in text and "hold at eps_a" in text


def test_units_map_of_a_record():
    rec = {"bulk_modulus": 1.0, "nested": {"pressure": 2.0, "rows": [{"wave_speed_p": 3.0}]}, "label": "A"}
    assert units_of(rec) == {"bulk_modulus": "Pa", "pressure": "Pa", "wave_speed_p": "m/s"}
    assert all(isinstance(u, str) and u for u in UNITS.values())


@pytest.fixture
def fcc_file(tmp_path, fcc):
    path = tmp_path / "fcc.h5"
    io.save(path, fcc, log={"time": [0.0, 1.0], "packing_fraction": [0.7, 0.7], "step": [0, 1]})
    return path


@pytest.mark.filterwarnings("ignore::quasistatic.classify.ExtrapolationWarning")
@pytest.mark.parametrize("command", ["moduli", "stability", "texture", "classify", "info", "network"])
def test_every_json_output_has_its_units(command, fcc_file, capsys):
    assert main([command, str(fcc_file), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["units"] == units_of({k: v for k, v in d.items() if k != "units"})
    if command in ("moduli", "classify", "info"):
        assert d["units"]["packing_fraction"] == "1"
    if command == "moduli":
        assert d["units"]["bulk_modulus"] == "Pa" and d["units"]["wave_speed_s"] == "m/s"


def test_hdf5_datasets_carry_their_units(fcc_file, fcc):
    with h5py.File(fcc_file) as f:
        assert f["packing/positions"].attrs["units"] == "m"
        assert f["packing/radii"].attrs["units"] == "m" and f["packing/box"].attrs["units"] == "m"
        assert f["log/time"].attrs["units"] == "s" and f["log/packing_fraction"].attrs["units"] == "1"
        assert "units" not in f["log/step"].attrs  # a count: no unit to state
    back = io.load(fcc_file)
    assert (back.positions == fcc.positions).all() and (back.radii == fcc.radii).all()
