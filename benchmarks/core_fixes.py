"""Measured gains of suggested core changes, by monkeypatching (the core files are unchanged).

Each patch is checked to give the same result as the original, then both are timed
(minimum of ``--repeats``; CPU and wall time, load average noted):

* ``contacts``  quasistatic.contacts._candidate_pairs: np.unique(key, axis=0) on (npairs, 5)
                rows → one int64 key per pair, np.unique on 1-D.
* ``reduce``    quasistatic.reduction.reduce_dofs: Python loop over the active grains →
                vectorised column numbering (loop only over two-contact grains).
* ``spin``      quasistatic.reduction._spin_axis_blocks: one boolean mask over all contacts per
                two-contact grain (O(k·nc)) → one argsort of the contact ends (O(nc log nc + k)).
* ``assembly``  quasistatic.assembly.assemble, the scatter into K: COO with nc·144 int64 indices
                → BSR with 4 blocks of 6×6 per contact, then CSR.
* ``nnz``       quasistatic.linalg._cholmod_factor: ``f.L().nnz`` (converts the supernodal factor
                to a simplicial one and copies L into SciPy) → no copy; time, memory and the
                subsequent 6 solves.

Usage: python benchmarks/core_fixes.py --n 64000 --which contacts,reduce
       python benchmarks/core_fixes.py --n 4000 --which nnz
Results are appended to benchmarks/results/core_fixes.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import quasistatic.contacts as qc  # noqa: E402
import quasistatic.linalg as ql  # noqa: E402
import quasistatic.reduction as qr  # noqa: E402


# -- patched versions ------------------------------------------------------------------
def candidate_pairs_1d(packing, cutoff):
    """As quasistatic.contacts._candidate_pairs, with a 1-D int64 key for the final unique/sort."""
    box = packing.box
    s = box.fractional(packing.positions)
    s = s - np.floor(s)
    margin = cutoff / box.widths
    shells = np.ceil(margin).astype(int)
    pts, idx, img = [], [], []
    rng = [range(-m, m + 1) for m in shells]
    for kx in rng[0]:
        for ky in rng[1]:
            for kz in rng[2]:
                k = np.array([kx, ky, kz])
                sk = s + k
                keep = np.all((sk > -margin) & (sk < 1.0 + margin), axis=1)
                if np.any(keep):
                    pts.append(sk[keep])
                    idx.append(np.nonzero(keep)[0])
                    img.append(np.broadcast_to(k, (int(keep.sum()), 3)))
    pts = box.cartesian(np.concatenate(pts))
    idx = np.concatenate(idx)
    img = np.concatenate(img)
    pairs = qc.cKDTree(pts).query_pairs(cutoff, output_type="ndarray")
    if pairs.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.int64), s
    a, b = pairs[:, 0], pairs[:, 1]
    i, j = idx[a], idx[b]
    k = img[b] - img[a]
    swap = (i > j) | ((i == j) & (k[:, 0] * 9 + k[:, 1] * 3 + k[:, 2] < 0))
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    k = np.where(swap[:, None], -k, k)
    keep = ~((i == j) & np.all(k == 0, axis=1))
    i, j, k = i[keep], j[keep], k[keep]
    n = packing.n
    span = int(2 * shells.max() + 1)  # image components lie in [-span+1, span-1] after the difference
    code = ((k[:, 0] + span) * (2 * span + 1) + (k[:, 1] + span)) * (2 * span + 1) + (k[:, 2] + span)
    key = (i.astype(np.int64) * n + j) * (2 * span + 1) ** 3 + code  # same order as (i, j, k) rows
    key, first = np.unique(key, return_index=True)
    return i[first].astype(np.int64), j[first].astype(np.int64), k[first].astype(np.int64), s


def reduce_dofs_vectorised(packing, contacts, system, frictionless):
    """As quasistatic.reduction.reduce_dofs, with the column numbering vectorised."""
    n, p = packing.n, system.dofs_per_particle
    ratt = qr.find_rattlers(contacts, n, frictionless)
    back = qr.backbone_contacts(contacts, ratt)
    counts = np.bincount(contacts.i[back], minlength=n) + np.bincount(contacts.j[back], minlength=n)
    active = np.nonzero(~ratt)[0]
    if active.size == 0:
        raise qr.SingularStiffnessError("no grain carries force")
    two = np.nonzero((~ratt) & (counts == 2))[0] if p == 6 else np.zeros(0, np.int64)
    candidates = active[counts[active] > 2] if p == 6 else active
    pinned = int(candidates[0] if candidates.size else active[0])
    is_two = np.zeros(n, bool)
    is_two[two] = True
    width = np.where(is_two[active], 5, np.where(active == pinned, p - 3, p))  # columns of each active grain
    start = np.concatenate([[0], np.cumsum(width)[:-1]])
    ncol = int(width.sum())
    scale = np.ones((n, p))
    if p == 6:
        scale[:, 3:] = 1.0 / packing.radii[:, None]
    rows, cols, vals = [], [], []
    plain = ~is_two[active]
    g, st = active[plain], start[plain]
    loc = np.tile(np.arange(p), (g.size, 1))
    colm = st[:, None] + loc - np.where(g == pinned, 3, 0)[:, None]
    m = ~((g == pinned)[:, None] & (loc < 3))
    rows.append((g[:, None] * p + loc)[m])
    cols.append(colm[m])
    vals.append(scale[g[:, None], loc][m])
    if two.size:
        blocks = qr._spin_axis_blocks(packing, contacts, two, back)
        pos = dict(zip(active.tolist(), start.tolist()))
        for gg, blk in zip(two.tolist(), blocks):
            blk = blk * scale[gg][:, None]
            r, c = np.nonzero(np.abs(blk) > 0)
            rows.append(gg * p + r)
            cols.append(pos[gg] + c)
            vals.append(blk[r, c])
    q = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n * p, ncol))
    return qr.Reduction(q, ratt, pinned, two, p)


def spin_axis_blocks_sorted(packing, contacts, grains, back):
    """As quasistatic.reduction._spin_axis_blocks, finding each grain's two contacts from one sort."""
    out = np.zeros((len(grains), 6, 5))
    li, lj = contacts.lever_arms(packing.radii)
    bi, bj = contacts.i[back], contacts.j[back]
    pts_i = li[back, None] * contacts.normal[back]
    pts_j = -lj[back, None] * contacts.normal[back]
    # contact points of every backbone contact seen from each of its two grains, grouped by grain
    owner = np.concatenate([bi, bj])
    pts = np.concatenate([pts_i, pts_j])
    order = np.argsort(owner, kind="stable")  # stable: i-side points first, as the original
    owner, pts = owner[order], pts[order]
    first = np.searchsorted(owner, grains)
    for row, g in enumerate(grains):
        c1, c2 = pts[first[row]], pts[first[row] + 1]
        axis = c2 - c1
        axis = axis / np.linalg.norm(axis)
        mode = np.concatenate([np.cross(c1, axis), packing.radii[g] * axis])
        mode /= np.linalg.norm(mode)
        u, _, _ = np.linalg.svd(np.eye(6) - np.outer(mode, mode))
        out[row] = u[:, :5]
    return out


def fix_spin(p, repeats, counts=(100, 1000)):
    """_spin_axis_blocks on k grains (taken at random among the backbone; the function only needs
    two backbone contacts per grain, so the cost is what k two-contact grains would cost)."""
    from quasistatic.backbone import backbone_contacts, rattlers
    from quasistatic.contacts import find_contacts

    c = find_contacts(p)
    ratt = rattlers(c, p.n, False)
    back = backbone_contacts(c, ratt)
    rng = np.random.default_rng(0)
    res = {"n_backbone_contacts": int(back.sum())}
    for k in counts:
        g = np.sort(rng.choice(np.nonzero(~ratt)[0], k, replace=False))
        ref, w0, c0 = timed(lambda: qr._spin_axis_blocks(p, c, g, back), repeats)
        new, w1, c1 = timed(lambda: spin_axis_blocks_sorted(p, c, g, back), repeats)
        res[str(k)] = {"original_s": w0, "original_cpu_s": c0, "patched_s": w1, "patched_cpu_s": c1,
                       "max_difference": float(np.abs(np.abs(ref) - np.abs(new)).max())}
    return res


def fix_assembly(p, repeats):
    """The scatter of the per-contact blocks into K (assembly.assemble, 'K = −Σ Eᵀ J E'):
    COO with nc·(2p)² int64 row and column indices → BSR with 4 p×p blocks per contact
    (int32 block indices), then CSR.  Time and traced peak memory (tracemalloc) of that step alone."""
    import tracemalloc

    from quasistatic.assembly import _expansion, contact_jacobians, contact_stiffnesses
    from quasistatic.contacts import find_contacts

    c = find_contacts(p)
    kn, kt = contact_stiffnesses(p, c)
    jac = contact_jacobians(p, c, kn, kt, True)
    pp = 6
    e = _expansion(pp)
    n = p.n

    def original():
        kloc = -(e.T @ jac @ e)
        local = np.arange(2 * pp)
        dof = np.where(local < pp, c.i[:, None] * pp + local, c.j[:, None] * pp + local - pp)
        rows = np.broadcast_to(dof[:, :, None], kloc.shape).ravel()
        cols = np.broadcast_to(dof[:, None, :], kloc.shape).ravel()
        k = sp.coo_matrix((kloc.ravel(), (rows, cols)), shape=(n * pp, n * pp)).tocsr()
        k.sum_duplicates()
        return k

    def blocked():
        kloc = -(e.T @ jac @ e)  # (nc, 2p, 2p) = 4 blocks (ii, ij, ji, jj)
        blocks = kloc.reshape(-1, 2, pp, 2, pp).transpose(0, 1, 3, 2, 4).reshape(-1, pp, pp)
        g = np.stack([c.i, c.j], 1).astype(np.int32)
        br = np.repeat(g, 2, axis=1).ravel()  # block rows: i, i, j, j
        bc = np.tile(g, (1, 2)).ravel()  # block cols: i, j, i, j
        order = np.lexsort((bc, br))
        br, bc, blocks = br[order], bc[order], blocks[order]
        key = br.astype(np.int64) * n + bc
        uniq, start = np.unique(key, return_index=True)
        summed = np.add.reduceat(blocks, start, axis=0)
        indptr = np.searchsorted(uniq // n, np.arange(n + 1)).astype(np.int32)
        kb = sp.bsr_matrix((summed, (uniq % n).astype(np.int32), indptr), shape=(n * pp, n * pp))
        return kb.tocsr()

    res = {}
    for name, fn in (("original", original), ("patched", blocked)):
        k, w, cpu = timed(fn, repeats)
        tracemalloc.start()
        fn()
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        res[name] = {"s": w, "cpu_s": cpu, "traced_peak_bytes": peak}
        res[name + "_matrix"] = k
    a, b = res.pop("original_matrix"), res.pop("patched_matrix")
    d = abs(a - b).max()
    res["max_difference_relative"] = float(d / abs(a).max())
    res["n_contacts"] = len(c)
    return res


def cholmod_factor_no_copy(a, ordering):
    """As quasistatic.linalg._cholmod_factor (0.4 API) without f.L(): nnz(L) not computed."""
    ch = ql._cholmod
    n = a.shape[0]
    scale = float(np.abs(a.diagonal()).max()) if n else 1.0
    try:
        f = ch.cholesky(a, ordering_method=ordering, mode="supernodal")
    except Exception as exc:
        if "positive definite" in str(exc).lower():
            raise ql._not_pd(str(exc), None, scale, None) from None
        raise ql.StiffnessError(f"CHOLMOD failed: {exc}") from None
    return ql.Factor(n, "cholmod", ordering, -1, f.solve_A)


# -- measurement -----------------------------------------------------------------------
def _cpu():
    import resource

    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def timed(fn, repeats):
    best_w, best_c, out = np.inf, np.inf, None
    for _ in range(repeats):
        c0, t0 = _cpu(), time.perf_counter()
        out = fn()
        best_w, best_c = min(best_w, time.perf_counter() - t0), min(best_c, _cpu() - c0)
    return out, best_w, best_c


def fix_contacts(p, repeats):
    from quasistatic.contacts import find_contacts

    ref, w0, c0 = timed(lambda: find_contacts(p), repeats)
    orig = qc._candidate_pairs
    qc._candidate_pairs = candidate_pairs_1d
    try:
        new, w1, c1 = timed(lambda: find_contacts(p), repeats)
    finally:
        qc._candidate_pairs = orig
    same = all(np.array_equal(getattr(ref, f), getattr(new, f)) for f in ("i", "j", "image", "overlap"))
    return {"original_s": w0, "original_cpu_s": c0, "patched_s": w1, "patched_cpu_s": c1, "identical": bool(same)}


def fix_reduce(p, repeats):
    from quasistatic.assembly import assemble
    from quasistatic.contacts import find_contacts

    c = find_contacts(p)
    s = assemble(p, c)
    ref, w0, c0 = timed(lambda: qr.reduce_dofs(p, c, s, False), repeats)
    new, w1, c1 = timed(lambda: reduce_dofs_vectorised(p, c, s, False), repeats)
    same = (ref.Q.shape == new.Q.shape and abs(ref.Q - new.Q).max() == 0 and ref.pinned == new.pinned)
    return {"original_s": w0, "original_cpu_s": c0, "patched_s": w1, "patched_cpu_s": c1, "identical": bool(same),
            "two_contact_grains": int(ref.spin_modes.size)}


def _peak():
    with open("/proc/self/status") as f:
        return next(int(x.split()[1]) * 1024 for x in f if x.startswith("VmHWM"))


def nnz_worker(path, variant):
    """One fresh process: factorization + 6 solves with the original or the patched _cholmod_factor."""
    from quasistatic.assembly import assemble
    from quasistatic.contacts import find_contacts
    from quasistatic.io import load
    from quasistatic.reduction import reduce_dofs, reduced_solver

    p = load(path)
    c = find_contacts(p)
    s = assemble(p, c)
    r = reduce_dofs(p, c, s, False)
    if variant == "patched":
        ql._cholmod_factor = cholmod_factor_no_copy
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    rss0 = _peak()
    c0, t0 = _cpu(), time.perf_counter()
    sol = reduced_solver(s, r, method="cholmod", packing=p)
    tf, cf = time.perf_counter() - t0, _cpu() - c0
    peak_f = _peak()
    c0, t0 = _cpu(), time.perf_counter()
    x = sol.solve(s.xi, s.xi_scale)
    ts, cs = time.perf_counter() - t0, _cpu() - c0
    return {"factorization_s": tf, "factorization_cpu_s": cf, "solve_s": ts, "solve_cpu_s": cs,
            "peak_increment_bytes": peak_f - rss0, "x_norm": float(np.linalg.norm(x)), "nnz": sol.factor.nnz_factor}


def fix_nnz(path, repeats):
    res = {}
    for variant in ("original", "patched"):
        runs = []
        for _ in range(repeats):
            r = subprocess.run([sys.executable, __file__, "--nnz-worker", str(path), variant], capture_output=True,
                               text=True)
            runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
        res[variant] = {k: (min(x[k] for x in runs) if k != "x_norm" else runs[0][k]) for k in runs[0]}
    res["identical"] = bool(abs(res["original"]["x_norm"] - res["patched"]["x_norm"]) <= 1e-12 * res["original"]["x_norm"])
    return res


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--nnz-worker":
        print(json.dumps(nnz_worker(argv[1], argv[2])))
        return
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--which", default="contacts,reduce,nnz")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default=str(HERE / "results" / "core_fixes.json"))
    args = ap.parse_args(argv)
    import make_packings as mk
    from quasistatic.io import load

    path = mk.cache_path(args.n, 1)
    p = mk.load_or_make(args.n)
    res = {}
    for w in args.which.split(","):
        load_before = os.getloadavg()[0]
        r = {"contacts": lambda: fix_contacts(p, args.repeats), "reduce": lambda: fix_reduce(p, args.repeats),
             "nnz": lambda: fix_nnz(path, args.repeats), "spin": lambda: fix_spin(p, args.repeats),
             "assembly": lambda: fix_assembly(p, args.repeats)}[w]()
        r.update(n=args.n, loadavg_before=load_before, loadavg_after=os.getloadavg()[0], repeats=args.repeats,
                 when=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))
        res[w] = r
        print(w, json.dumps(r), flush=True)
    out = Path(args.out)
    old = json.loads(out.read_text()) if out.exists() else {}
    old.setdefault(str(args.n), {}).update(res)
    out.write_text(json.dumps(old, indent=1))


if __name__ == "__main__":
    main()
