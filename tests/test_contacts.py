"""Contact detection: brute force agreement, periodic and sheared cells, linear cost."""

import numpy as np
import pytest

import quasistatic as q
from quasistatic.lattices import random_packing


def brute_force(p):
    """All (i, j, image) with overlap > 0 by checking every pair and images in [-2, 2]³."""
    out = set()
    h = p.box.matrix
    rng = range(-2, 3)
    for i in range(p.n):
        for j in range(i, p.n):
            for kx in rng:
                for ky in rng:
                    for kz in rng:
                        k = np.array([kx, ky, kz])
                        if i == j and not np.any(k):
                            continue
                        l = p.positions[j] + h @ k - p.positions[i]
                        if np.linalg.norm(l) < p.radii[i] + p.radii[j]:
                            key = (i, j, kx, ky, kz) if (i < j or (kx, ky, kz) > (0, 0, 0)) else (i, j, -kx, -ky, -kz)
                            out.add(key)
    return out


@pytest.mark.parametrize("shear", [0.0, 0.4])
def test_against_brute_force(shear):
    rng = np.random.default_rng(0)
    n = 40
    length = 5.0
    h = np.diag([length, length * 0.9, length * 1.1])
    h[0, 1] = shear * length
    h[1, 2] = -0.5 * shear * length
    box = q.Box(h)
    pos = box.cartesian(rng.random((n, 3)))
    radii = rng.uniform(0.3, 0.7, n)
    p = q.Packing(pos, radii, box, q.Material(q.Linear(1.0, 0.5, 0.3), 1.0))
    c = q.find_contacts(p, max_overlap=1.0)
    got = {(int(a), int(b), *map(int, k)) for a, b, k in zip(c.i, c.j, c.image)}
    assert got == brute_force(p)
    assert np.allclose(np.linalg.norm(c.normal, axis=1), 1)
    l = p.positions[c.j] + box.cartesian(c.image.astype(float)) - p.positions[c.i]
    assert np.allclose(l, c.branch, rtol=0, atol=1e-12)


def test_unwrapped_positions_keep_images_consistent():
    """Grains moved by a whole cell vector: same contacts, same branch vectors, images adjusted."""
    p = random_packing(50, 0.3, 2)
    c = q.find_contacts(p, max_overlap=1.0)
    s = p.box.fractional(p.positions)
    shift = np.where(s < 0.5, 1, 0) * (np.random.default_rng(2).random((p.n, 1)) < 0.5)
    moved = q.Packing(p.positions + p.box.cartesian(shift.astype(float)), p.radii, p.box)
    c2 = q.find_contacts(moved, max_overlap=1.0)
    assert np.any(shift) and len(c) == len(c2)
    assert np.allclose(c.branch, c2.branch, rtol=0, atol=1e-12)
    assert np.array_equal(c2.image, c.image + shift[c.i] - shift[c.j])


def test_carried_forces_are_joined_by_pair_and_image():
    from builders import disordered_fcc
    p = disordered_fcc()
    cf = p.contact_forces
    # flip the orientation of half the carried pairs: forces must come back oriented i -> j
    flip = np.arange(len(cf)) % 2 == 0
    i = np.where(flip, cf.j, cf.i)
    j = np.where(flip, cf.i, cf.j)
    img = np.where(flip[:, None], -cf.image, cf.image)
    t = np.where(flip[:, None], -cf.tangential_force, cf.tangential_force)
    p2 = p.with_forces(q.ContactForces(i, j, img, cf.normal_force, t))
    a, b = q.find_contacts(p), q.find_contacts(p2)
    assert np.array_equal(a.tangential_force, b.tangential_force)
    assert np.array_equal(a.normal_force, b.normal_force)


def test_carried_force_of_open_pair_is_dropped_with_warning():
    from builders import disordered_fcc
    p = disordered_fcc()
    cf = p.contact_forces
    extra = q.ContactForces(np.append(cf.i, 0), np.append(cf.j, 0), np.vstack([cf.image, [[0, 0, 1]]]),
                            np.append(cf.normal_force, 1.0), np.vstack([cf.tangential_force, [[0.1, 0, 0]]]))
    with pytest.warns(UserWarning, match="1 carried contact force"):
        c = q.find_contacts(p.with_forces(extra))
    assert len(c) == len(cf)
