"""Pictures: each renders to a non-trivial PNG; matplotlib stays out of ``import quasistatic``."""

from __future__ import annotations

import subprocess
import sys

import pytest
from builders import relaxed_packing  # noqa: E402

from quasistatic import Box, InputError, Packing, find_contacts
from quasistatic.network import network_summary
from quasistatic.plots import plot_force_distribution, plot_slice, plot_texture
from quasistatic.texture import texture

D = 1e-3


@pytest.fixture(scope="module")
def packing():
    return relaxed_packing(400, 0.62, seed=1)


def _is_png(path) -> bool:
    data = path.read_bytes()
    return data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_plot_texture(tmp_path, packing):
    out = tmp_path / "texture.png"
    plot_texture(texture(packing), out)
    assert _is_png(out) and not list(tmp_path.glob("*.tmp"))
    plot_texture(texture(packing, axis=1), tmp_path / "t.svg")
    assert (tmp_path / "t.svg").read_text().startswith("<?xml")


def test_plot_force_distribution(tmp_path, packing):
    plot_force_distribution(network_summary(packing), tmp_path / "forces.png")
    assert _is_png(tmp_path / "forces.png")


@pytest.mark.parametrize("axis", [1, 3])
def test_plot_slice(tmp_path, packing, axis):
    c = find_contacts(packing)
    plot_slice(packing, tmp_path / f"slice{axis}.png", c, axis=axis)
    assert _is_png(tmp_path / f"slice{axis}.png")


def test_plot_errors(tmp_path, packing):
    with pytest.raises(InputError, match="format"):
        plot_texture(texture(packing), tmp_path / "t.bmp")
    ring = Packing([[0, 0, 0], [0.999 * D, 0, 0]], [D / 2, D / 2], Box.cubic(1e-2))  # one contact: no backbone
    with pytest.raises(InputError, match="no force distribution"):
        plot_force_distribution(network_summary(ring), tmp_path / "f.png")
    with pytest.raises(InputError, match="axis"):
        plot_slice(packing, tmp_path / "s.png", axis=0)
    with pytest.raises(InputError, match="thickness"):
        plot_slice(packing, tmp_path / "s.png", thickness=0.0)
    tilted = packing.deformed([[1, 0, 0], [0, 1, 0], [0.01, 0, 1]])  # first cell vector leaves the x-y plane
    with pytest.raises(InputError, match="not in the slice plane"):
        plot_slice(tilted, tmp_path / "s.png", axis=3)
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_plot_slice_sheared_cell(tmp_path, packing):
    """Simple shear x += γ z: the slab normal to z is still periodic in x and y."""
    sheared = packing.deformed([[1, 0, 0.01], [0, 1, 0], [0, 0, 1]])
    plot_slice(sheared, tmp_path / "sheared.png", axis=3, position=0.0)
    assert _is_png(tmp_path / "sheared.png")


def test_import_does_not_load_matplotlib_or_networkx():
    code = "import sys, quasistatic, quasistatic.texture; print('matplotlib' in sys.modules, 'networkx' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_plots_return_the_figure_and_save_only_with_a_path(tmp_path, packing, monkeypatch):
    """Notebook use: the Figure comes back, no file is written without a path; ``ax=`` draws
    a one-panel picture into a given Axes of another figure; a multi-panel one takes an
    empty ``fig=``."""
    from matplotlib.figure import Figure

    from quasistatic.plots import plot_triaxial

    monkeypatch.chdir(tmp_path)
    fig = plot_texture(texture(packing))
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    host = Figure()
    left, right = host.subplots(1, 2)
    assert plot_texture(texture(packing), ax=left) is host
    assert plot_force_distribution(network_summary(packing), ax=right) is host
    assert left.get_title().startswith("Contact orientations") and right.get_title() == "Normal-force distribution"
    assert isinstance(plot_slice(packing, axis=3), Figure)
    rec = {"eps_a": [0.0, 0.01, 0.02], "q_p": [0.0, 0.5, 0.6], "eps_v": [0.0, 1e-3, 2e-3],
           "packing_fraction": [0.64, 0.639, 0.638], "coordination_backbone": [6.1, 5.9, 5.8],
           "n2": [0.33, 0.34, 0.35], "n4": [0.2, 0.21, 0.22]}
    empty = Figure()
    assert plot_triaxial([("A1", rec)], fig=empty) is empty and len(empty.axes) == 6
    with pytest.raises(InputError, match="empty Figure"):
        plot_triaxial([("A1", rec)], fig=empty)
    assert not list(tmp_path.iterdir())
    plot_triaxial([("A1", rec)], tmp_path / "t.png")
    assert _is_png(tmp_path / "t.png")
