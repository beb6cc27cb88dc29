"""Pictures: texture histogram with its Legendre curve, force distribution, packing slice,
triaxial curves, contact orientations along a path, moduli along a path, tangent check.

The only module that imports matplotlib, lazily inside the functions and without pyplot
(a :class:`matplotlib.figure.Figure` on the Agg canvas), so ``import quasistatic`` stays fast
and no global backend state is touched.  Every ``plot_*`` function returns the
:class:`~matplotlib.figure.Figure` it drew, and writes it to ``path`` only when one is given
(atomically; format from the suffix: .png, .svg, .pdf).  The one-panel pictures take
``ax=`` (draw into that Axes, e.g. one panel of a notebook's figure: the figure returned is
its figure); the multi-panel ones (triaxial curves, stress–dilatancy, tangent check) lay out
their own panels and take ``fig=`` instead (an empty Figure to draw them into).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError
from .io import atomic_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["plot_texture", "plot_force_distribution", "plot_slice", "plot_triaxial", "plot_orientation_path",
           "plot_path_moduli", "plot_tangent_check", "plot_stress_dilatancy"]

_FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}


def _figure(width: float = 6.0, height: float = 4.5):
    from .optional import require

    require("matplotlib")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _axes(ax, width: float = 6.0, height: float = 4.5):
    """(figure, axes): ``ax`` and its figure, or a new figure of one axes."""
    if ax is not None:
        return ax.figure, ax
    fig = _figure(width, height)
    return fig, fig.add_subplot()


def _panels(fig, width: float, height: float):
    """``fig`` (an empty Figure given by the caller) or a new one of that size."""
    if fig is None:
        return _figure(width, height)
    if fig.axes:
        raise InputError("fig: give an empty Figure (this picture lays out its own panels)")
    return fig


def _done(fig, path):
    """``fig``, written to ``path`` first if one is given."""
    if path is not None:
        _save(fig, path)
    return fig


def check_picture_path(path, what: str = "picture") -> str:
    """The picture format of ``path`` from its suffix; InputError naming ``what`` if unknown."""
    fmt = _FORMATS.get(Path(path).suffix.lower())
    if fmt is None:
        raise InputError(f"{what} {path}: unknown picture format {Path(path).suffix!r}; use .png, .svg or .pdf")
    return fmt


def _save(fig, path) -> Path:
    path = Path(path)
    fmt = check_picture_path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt)
    return path


def plot_texture(tex, path=None, *, ax=None, title: str | None = None) -> Figure:
    """Histogram of |cos θ| summing to z (bars) with the Legendre reconstruction over it.

    ``tex``: a :class:`quasistatic.texture.Texture`.  The curve is z · 2 f(x) · Δx (Δx the bin
    width), the height a bar of width Δx would have under the reconstructed density f, so bars
    and curve share the normalisation Σ = z; the text box gives ⟨n²⟩, ⟨n⁴⟩ and the isotropic
    values 1/3, 1/5.
    """
    edges, hist = np.asarray(tex.bin_edges), np.asarray(tex.histogram)
    width = np.diff(edges)
    zname = "z*" if tex.which == "backbone" else "z"
    fig, ax = _axes(ax)
    ax.bar(edges[:-1], hist, width=width, align="edge", color="#9ecae1", edgecolor="#3182bd",
           label=f"contacts ({tex.which}), Σ = {hist.sum():.3f}")
    x = np.linspace(0.0, 1.0, 401)
    dx = float(width.mean())
    ax.plot(x, tex.coordination * 2.0 * tex.legendre(x) * dx, color="#d62728", lw=2,
            label=r"Legendre: $\frac{1}{2}+\frac{5}{2}\langle P_2\rangle P_2+\frac{9}{2}\langle P_4\rangle P_4$")
    ax.axhline(tex.coordination * dx, color="0.4", ls=":", lw=1, label=f"isotropic ({zname} Δx)")
    axis = tex.axis if isinstance(tex.axis, int) else "e"
    ax.set_xlabel(rf"$|\cos\theta|$ (θ: angle between normal and axis {axis})")
    ax.set_ylabel(f"contacts per grain in bin (Δx = {dx:.3g})")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.25 * max(float(hist.max()), float((tex.coordination * 2 * tex.legendre(x) * dx).max())))
    ax.text(0.02, 0.97,
            f"{zname} = {tex.coordination:.3f}, {tex.n_contacts} contacts\n"
            rf"$\langle n^2\rangle$ = {tex.n2:.4f} (iso 1/3)" "\n"
            rf"$\langle n^4\rangle$ = {tex.n4:.4f} (iso 1/5)",
            transform=ax.transAxes, va="top", ha="left", fontsize=9,
            bbox=dict(boxstyle="round", fc="white", ec="0.7"))
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or f"Contact orientations: P(cos θ), normalised to {zname}")
    return _done(fig, path)


def plot_force_distribution(summary, path=None, *, ax=None, title: str | None = None) -> Figure:
    """P(F/⟨F⟩) of the backbone contacts (log y), from a :class:`quasistatic.network.NetworkSummary`."""
    if summary.force_density is None:
        raise InputError("no force distribution to plot: the packing has no force-carrying backbone contacts")
    edges, dens = np.asarray(summary.force_bin_edges), np.asarray(summary.force_density)
    fig, ax = _axes(ax)
    pos = dens > 0
    ax.bar(edges[:-1][pos], dens[pos], width=np.diff(edges)[pos], align="edge", color="#9ecae1",
           edgecolor="#3182bd", label=f"{summary.n_backbone_contacts} backbone contacts ({int((~pos).sum())} empty bins)")
    ax.set_ylim(0.5 * dens[pos].min(), 2.0 * dens[pos].max())
    ax.axvline(1.0, color="#d62728", ls="--", lw=1,
               label=f"F = ⟨F⟩ = {summary.mean_normal_force:.3g} N (strong: {summary.strong_fraction:.1%})")
    ax.set_yscale("log")
    ax.set_xlim(0, edges[-1])
    ax.set_xlabel(r"$F_N / \langle F_N\rangle$")
    ax.set_ylabel(r"$P(F_N/\langle F_N\rangle)$ (probability density)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or "Normal-force distribution")
    return _done(fig, path)


def _in_plane_axes(axis: int) -> tuple[int, int]:
    return {1: (1, 2), 2: (0, 2), 3: (0, 1)}[axis]


def plot_slice(packing, path=None, contacts=None, *, axis: int = 3, position: float | None = None,
               thickness: float | None = None, ax=None, title: str | None = None) -> Figure:
    """A slab of ``packing`` normal to ``axis`` (1, 2, 3) with the force chains in it.

    The slab is centred on the plane x_axis = ``position`` (m; default the middle of the
    cell) and has ``thickness`` (m; default the mean diameter).  Grains whose centre lies in
    the slab are drawn as their cross-section by the mid-plane (radius √(R² − δ²), δ the
    centre's distance to the plane; rattlers hollow); contacts between two such grains as
    segments between the projected centres, width ∝ F_N (strong contacts, F_N > ⟨F_N⟩ over
    the backbone, dark).  Periodic images are drawn by repeating grains and segments with the
    in-plane cell vectors and clipping to the cell.  Coordinates are in units of the mean
    diameter.  The cell's other two vectors must lie in the plane (true for orthorhombic
    cells, shears within the plane and tilts of the normal cell vector).
    """
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Polygon

    from .backbone import rattlers
    from .contacts import find_contacts
    from .laws import is_frictionless

    if axis not in (1, 2, 3):
        raise InputError(f"axis must be 1, 2 or 3, got {axis!r}")
    a = axis - 1
    b, c = _in_plane_axes(axis)
    h = packing.box.matrix
    others = [k for k in range(3) if k != a]
    if np.any(np.abs(h[a, others]) > 1e-12 * np.abs(h).max()):
        raise InputError("plot_slice: the cell's other two vectors are not in the slice plane (sheared across it)")
    period = float(h[a, a])
    contacts = find_contacts(packing) if contacts is None else contacts
    dmean = 2.0 * float(packing.radii.mean())
    pos = packing.box.wrap(packing.positions)
    z0 = 0.5 * period if position is None else float(position)
    t = dmean if thickness is None else float(thickness)
    if not t > 0:
        raise InputError(f"thickness must be positive, got {thickness!r}")
    delta = pos[:, a] - z0
    k = np.round(delta / period)
    delta -= period * k
    pos = pos.copy()
    pos -= k[:, None] * h[:, a]  # the image nearest the plane (moves in-plane too if the cell is sheared)
    inslab = np.abs(delta) <= 0.5 * t
    if not inslab.any():
        raise InputError("plot_slice: no grain centre lies in the slab; move or thicken it")
    ratt = rattlers(contacts, packing.n, is_frictionless(packing.material.law))

    shifts = [p * h[[b, c], b] + q * h[[b, c], c] for p in (-1, 0, 1) for q in (-1, 0, 1)]
    corners = np.array([[0, 0], h[[b, c], b], h[[b, c], b] + h[[b, c], c], h[[b, c], c]]) / dmean
    fig, ax = _axes(ax, 6.4, 6.0)
    cell = Polygon(corners, closed=True, fill=False, ec="0.3", lw=1)
    ax.add_patch(cell)
    clip = Polygon(corners, closed=True, transform=ax.transData)

    idx = np.nonzero(inslab)[0]
    rcut = np.sqrt(np.maximum(packing.radii[idx] ** 2 - delta[idx] ** 2, 0.0)) / dmean
    xy = pos[idx][:, [b, c]] / dmean
    for hollow in (False, True):
        sel = ratt[idx] == hollow
        patches = [Circle(p + s / dmean, r) for s in shifts for p, r in zip(xy[sel], rcut[sel])]
        if patches:
            pc = PatchCollection(patches, facecolor="none" if hollow else "#deebf7",
                                 edgecolor="0.55" if hollow else "#6baed6", lw=0.6, ls="--" if hollow else "-")
            pc.set_clip_path(clip)
            ax.add_collection(pc)

    both = inslab[contacts.i] & inslab[contacts.j]
    fn = contacts.normal_force[both]
    fmax = float(fn.max()) if fn.size else 0.0
    bb = ~(ratt[contacts.i] | ratt[contacts.j])
    fmean = float(contacts.normal_force[bb].mean()) if bb.any() else 0.0
    if fn.size and fmax > 0:
        start = pos[contacts.i[both]][:, [b, c]]
        seg = np.stack([start, start + contacts.branch[both][:, [b, c]]], axis=1)  # (m, 2, 2)
        segs = np.concatenate([seg + s for s in shifts]) / dmean
        widths = np.tile(4.0 * fn / fmax, len(shifts))
        strong = np.tile(fn > fmean, len(shifts))
        colors = np.where(strong[:, None], np.array([[0.65, 0.06, 0.08, 1.0]]), np.array([[0.2, 0.2, 0.2, 0.8]]))
        lc = LineCollection(segs, linewidths=widths, colors=colors, capstyle="round")
        lc.set_clip_path(clip)
        ax.add_collection(lc)
    handles = [
        Line2D([], [], color=(0.65, 0.06, 0.08), lw=2, label=f"strong: F_N > ⟨F_N⟩ = {fmean:.3g} N"),
        Line2D([], [], color=(0.2, 0.2, 0.2), lw=2, label="weak: F_N ≤ ⟨F_N⟩"),
        Line2D([], [], color="k", lw=4, label=f"width ∝ F_N; this width = {fmax:.3g} N (max)"),
        Line2D([], [], color="0.55", ls="none", marker="o", mfc="none", ms=8, label="rattler (section)"),
    ]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2, fontsize=8, frameon=False)
    pad = 0.02 * np.ptp(corners, axis=0).max()
    ax.set_xlim(corners[:, 0].min() - pad, corners[:, 0].max() + pad)
    ax.set_ylim(corners[:, 1].min() - pad, corners[:, 1].max() + pad)
    ax.set_aspect("equal")
    names = "xyz"
    ax.set_xlabel(f"{names[b]} / d   (d = {dmean:.4g} m, mean diameter)")
    ax.set_ylabel(f"{names[c]} / d")
    ax.set_title(title or (f"Slab |{names[a]} − {z0 / dmean:.2f} d| ≤ {0.5 * t / dmean:.2f} d: "
                           f"{idx.size} grains, {int(both.sum())} contacts"), fontsize=10)
    return _done(fig, path)


# ----------------------------------------------------------------------------- triaxial test
def _loading(record) -> dict:
    """Loading rows (kind == 1) of a triaxial record; all rows if it has no ``kind``."""
    rec = {k: np.asarray(v) for k, v in dict(record).items()}
    if "kind" not in rec:
        return rec
    sel = rec["kind"] == 1
    return {k: v[sel] for k, v in rec.items() if v.shape == sel.shape}


def plot_triaxial(curves, path=None, *, critical_q_p: float | None = None,
                  critical_packing_fraction: float | None = None,
                  smooth: float | None = None, fig=None, title: str | None = None) -> Figure:
    """The triaxial test against ε_a: q/P, ε_v, Φ, z*, ⟨n3²⟩, ⟨n3⁴⟩ (review Figs 6b, 12b).

    ``curves``: list of (label, record) with record a triaxial record (dict of 1-D arrays
    with eps_a, q_p, eps_v, packing_fraction, coordination_backbone, n2, n4; only the loading
    rows are drawn).  Curves whose label starts with the same letter share a colour family.
    ``critical_q_p``, ``critical_packing_fraction``: reference critical-state values drawn as
    dashed lines; the isotropic values 1/3 and 1/5 of the moments are dotted.  ``smooth``: draw
    q/P as its moving average over this width of ε_a (the raw chunk means of a long test hide
    a maximum in noise).
    """
    curves = list(curves)
    if not curves:
        raise InputError("plot_triaxial: no curves to draw")
    panels = [("q_p", "q / P"), ("eps_v", r"$\epsilon_v$ (contraction > 0)"),
              ("packing_fraction", r"packing fraction $\Phi$"), ("coordination_backbone", "z*"),
              ("n2", r"$\langle n_3^2\rangle$"), ("n4", r"$\langle n_3^4\rangle$")]
    fig = _panels(fig, 11.0, 6.6)
    axes = fig.subplots(2, 3, sharex=True)
    colors = _label_colors([c[0] for c in curves])
    for (label, rec), col in zip(curves, colors):
        r = _loading(rec)
        if "eps_a" not in r or r["eps_a"].size == 0:
            raise InputError(f"plot_triaxial: curve {label!r} has no loading rows (eps_a)")
        if smooth is not None:  # the averages need the record's own loading rows (a hold's repeated row dropped)
            from .md.statistics import loading_rows, moving_average

            r = loading_rows(rec) if "kind" in rec else r
            r["q_p"] = moving_average(r["q_p"], r["eps_a"], smooth)
        for ax, (key, _) in zip(axes.flat, panels):
            ax.plot(r["eps_a"], r[key], color=col, lw=0.9, label=label)
    for ax, (_key, name) in zip(axes.flat, panels):
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    if critical_q_p is not None:
        axes[0, 0].axhline(critical_q_p, color="k", ls="--", lw=1, label=f"critical q/P = {critical_q_p:.3g}")
    if critical_packing_fraction is not None:
        axes[0, 2].axhline(critical_packing_fraction, color="k", ls="--", lw=1,
                           label=rf"critical $\Phi$ = {critical_packing_fraction:.3g}")
    axes[1, 1].axhline(1.0 / 3.0, color="0.5", ls=":", lw=1, label="isotropic 1/3")
    axes[1, 2].axhline(0.2, color="0.5", ls=":", lw=1, label="isotropic 1/5")
    for ax in axes[1]:
        ax.set_xlabel(r"axial strain $\epsilon_a$")
    axes[0, 0].legend(fontsize=7, loc="best")
    for ax in (axes[0, 2], axes[1, 1], axes[1, 2]):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(title or "Triaxial compression (lateral stress P held)")
    return _done(fig, path)


def plot_stress_dilatancy(curves, relation, path=None, *, along=None, fig=None, title: str | None = None) -> Figure:
    """Stress–dilatancy of triaxial curves (:mod:`quasistatic.md.dilatancy`).

    Left: smoothed q/P against the dilatancy rate d = −dε_v/dε_a (points ε_a ≥
    relation.eps_min, every other grid point) with the line relation.m + relation.k d and
    Taylor's slope 1 through the same m.  Right: the smoothed q/P against ε_a of the curves
    labelled in ``along`` (default: all) with the relation's prediction from their own d
    (dashed).  ``curves``: list of (label, curve), a curve a dict with eps_a, q_p, eps_v (a
    record's loading rows); ``relation``: a :class:`~quasistatic.md.dilatancy.StressDilatancy`.
    """
    from .md.dilatancy import dilatancy_curve

    curves = list(curves)
    if not curves:
        raise InputError("plot_stress_dilatancy: no curves to draw")
    along = [c[0] for c in curves] if along is None else list(along)
    unknown = sorted(set(along) - {c[0] for c in curves})
    if unknown:
        raise InputError(f"plot_stress_dilatancy: along names unknown curves {unknown}")
    fig = _panels(fig, 11.0, 4.6)
    ax, bx = fig.subplots(1, 2)
    lo, hi = 0.0, 0.0
    for (label, c), col in zip(curves, _label_colors([c[0] for c in curves])):
        g, q, d = dilatancy_curve(c, relation.width, 0.0, what=f"curve {label}")
        use = g >= relation.eps_min
        ax.plot(d[use][::2], q[use][::2], ".", ms=3, color=col, label=label)
        lo, hi = min(lo, d[use].min()), max(hi, d[use].max())
        if label in along:
            bx.plot(g, q, color=col, lw=1.0, label=f"{label}")
            bx.plot(g[use], relation.predict(d[use]), color=col, lw=1.0, ls="--")
    x = np.linspace(lo, hi, 2)
    ax.plot(x, relation.predict(x), "k-", lw=1.2,
            label=f"q/P = {relation.m:.3f} + {relation.k:.3f} d (r.m.s. {relation.rms:.3f})")
    ax.plot(x, relation.m + x, "k:", lw=1.0, label="Taylor: slope 1")
    ax.set_xlabel(r"dilatancy rate $d = -d\epsilon_v/d\epsilon_a$")
    ax.set_ylabel("q / P")
    ax.legend(fontsize=7, loc="best", ncol=2)
    bx.axhline(relation.m, color="k", lw=0.8, ls=":")
    bx.set_xlabel(r"axial strain $\epsilon_a$")
    bx.set_ylabel("q / P")
    bx.set_title(f"solid: q/P; dashed: {relation.m:.3f} + {relation.k:.3f} d from the curve's own d", fontsize=8)
    bx.legend(fontsize=7, loc="best")
    for a in (ax, bx):
        a.grid(alpha=0.3)
    fig.suptitle(title or f"Stress–dilatancy (moving averages over {relation.width:g} of ε_a)")
    return _done(fig, path)


def _label_colors(labels):
    """A colour per label; labels with the same first letter (A1, A2 …) share a family."""
    from matplotlib import colormaps

    families = {}
    for lab in labels:
        families.setdefault(str(lab)[:1], []).append(lab)
    maps = ["Reds", "Blues", "Greens", "Purples", "Oranges", "Greys"]
    out = {}
    for k, labs in enumerate(families.values()):
        cmap = colormaps[maps[k % len(maps)]]
        for m, lab in enumerate(labs):
            out[lab] = cmap(0.85 - 0.45 * m / max(len(labs) - 1, 1))
    return [out[lab] for lab in labels]


def plot_orientation_path(textures, labels, path=None, *, legendre: int | None = -1, ax=None,
                          title: str | None = None) -> Figure:
    """P(cos θ) at several stages of a test (review Fig. 12a): the histograms of |cos θ| (each
    summing to its z*) as step curves, and the Legendre reconstruction from ⟨n3²⟩, ⟨n3⁴⟩ of
    the texture ``legendre`` (index; None: none) as a smooth curve.

    ``textures``: :class:`quasistatic.texture.Texture` objects on the same bins; ``labels``
    one per texture (e.g. "ε_a = 0.06").
    """
    textures = list(textures)
    labels = list(labels)
    if not textures or len(textures) != len(labels):
        raise InputError("plot_orientation_path: give one label per texture (at least one)")
    edges = np.asarray(textures[0].bin_edges)
    if any(np.asarray(t.bin_edges).shape != edges.shape or not np.allclose(t.bin_edges, edges) for t in textures):
        raise InputError("plot_orientation_path: the textures must share their bins")
    fig, ax = _axes(ax)
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    dx = float(np.diff(edges).mean())
    for k, (tex, lab) in enumerate(zip(textures, labels)):
        col = cmap(k / max(len(textures) - 1, 1))
        h = np.asarray(tex.histogram)
        ax.stairs(h, edges, color=col, lw=1.6, label=f"{lab}: z* = {tex.coordination:.3f}, "
                  rf"$\langle n_3^2\rangle$ = {tex.n2:.3f}")
    if legendre is not None:
        tex = textures[legendre]
        x = np.linspace(0.0, 1.0, 401)
        ax.plot(x, tex.coordination * 2.0 * tex.legendre(x) * dx, color="#d62728", lw=2,
                label=f"Legendre from <n3^2>, <n3^4> ({labels[legendre]})")
    ax.set_xlim(0, 1)
    ax.set_xlabel(r"$|\cos\theta|$ (θ: angle between contact normal and axis 3)")
    ax.set_ylabel(f"contacts per grain in bin (Δx = {dx:.3g}), sum = z*")
    top = max(float(np.max(t.histogram)) for t in textures)
    ax.set_ylim(0, 1.9 * top)  # room for the legend above the bars
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    ax.set_title(title or "Contact orientations along the triaxial test")
    return _done(fig, path)


def plot_path_moduli(moduli: dict, path=None, *, ax=None, title: str | None = None) -> Figure:
    """Voigt components of the tangent tensor against ε_a (review Fig. 11b).

    ``moduli``: dict with "eps_a" and "C11" … "C66" (Pa, arrays of equal length, NaN where
    missing), e.g. :func:`quasistatic.md.tangent.path_moduli`.  C11, C22, C33 solid; C12,
    C13, C23 dashed; C44, C55, C66 dotted; MPa.
    """
    try:
        eps = np.asarray(moduli["eps_a"], dtype=float)
    except KeyError:
        raise InputError("plot_path_moduli: moduli needs 'eps_a' and the components C11 ... C66") from None
    groups = (("C11", "C22", "C33", "-"), ("C12", "C13", "C23", "--"), ("C44", "C55", "C66", ":"))
    colors = ("#1f77b4", "#2ca02c", "#d62728")
    fig, ax = _axes(ax, 6.4, 4.8)
    for *names, ls in groups:
        for name, col in zip(names, colors):
            if name not in moduli:
                raise InputError(f"plot_path_moduli: component {name} missing")
            ax.plot(eps, np.asarray(moduli[name], dtype=float) / 1e6, ls=ls, color=col, marker="o", ms=3, label=name)
    ax.set_xlabel(r"axial strain $\epsilon_a$ of the equilibrated state")
    ax.set_ylabel("modulus (MPa)")
    ax.grid(alpha=0.3)
    ax.legend(ncol=3, fontsize=8, title="solid: normal, dashed: normal coupling, dotted: shear", title_fontsize=7)
    ax.set_title(title or "Tangent moduli along the triaxial test (Voigt notation)")
    return _done(fig, path)


def plot_tangent_check(result, path=None, *, fig=None, title: str | None = None) -> Figure:
    """The tangent check (review Fig. 9 insets): Δq and ε_v against the axial strain δ
    (log-log, loading and unloading) with the static prediction as lines of slope
    dq/dε_a and dε_v/dε_a, and the relative error of each measured slope against δ.

    ``result``: a :class:`quasistatic.md.tangent.TangentCheck` or its ``to_dict()``.
    """
    d = result.to_dict() if hasattr(result, "to_dict") else dict(result)
    try:
        amp = np.asarray(d["amplitudes"], dtype=float)
        strain = np.asarray(d["strain"], dtype=float)
        dq_pred, dev_pred = d["predicted"]
        p_ref = float(np.mean(d["reference"]["lateral_targets"]))
    except KeyError as exc:
        raise InputError(f"plot_tangent_check: result lacks {exc.args[0]!r}") from None
    fig = _panels(fig, 12.0, 4.0)
    a1, a2, a3 = fig.subplots(1, 3)
    x = np.geomspace(strain.min() / 2, strain.max() * 2, 50)
    for ax, key, pred, name in ((a1, "dq", dq_pred, r"$\Delta q / P$"), (a2, "dev", dev_pred, r"$\epsilon_v$")):
        scale = p_ref if key == "dq" else 1.0
        load = np.asarray(d[f"{key}_load"]) * strain / scale
        unload = np.asarray(d[f"{key}_unload"]) * strain / scale
        what = "(dq/dε_a)/P" if key == "dq" else "dε_v/dε_a"
        ax.loglog(x, pred * x / scale, color="k", lw=1, label=f"static: {what} = {pred / scale:.4g}")
        ax.loglog(strain, np.abs(load), "o", color="#d62728", label="MD loading: 0 → +δ")
        ax.loglog(strain, np.abs(unload), "s", mfc="none", color="#1f77b4", label="MD unloading: +δ → 0 (|change|)")
        ax.set_xlabel(r"axial strain amplitude $\delta$")
        ax.set_ylabel(name + " change over the increment")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, which="both")
    for key, mk, lab in (("err_dq_load", "o-", "dq/dε load"), ("err_dq_unload", "s--", "dq/dε unload"),
                         ("err_dev_load", "^-", "dε_v/dε load"), ("err_dev_unload", "v--", "dε_v/dε unload")):
        a3.loglog(amp, np.maximum(np.abs(np.asarray(d[key])), 1e-6), mk, ms=5, label=lab)
    a3.axhline(0.02, color="k", ls=":", lw=1, label="2 %")
    a3.set_xlabel(r"amplitude $\delta$")
    a3.set_ylabel("|slope / static − 1|")
    a3.legend(fontsize=7)
    a3.grid(alpha=0.3, which="both")
    fig.suptitle(title or "Small-strain triaxial slopes by MD against the stiffness-matrix tangent")
    return _done(fig, path)
