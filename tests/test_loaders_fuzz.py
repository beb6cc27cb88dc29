"""Property: a corrupted file gives a valid Packing or a FileFormatError / InputError — nothing else.

Part of the hostile-input suite (with tests/test_loaders_errors.py and
tests/test_hostile_loaders.py): runs in the default suite, a few seconds.

Valid files of every format are corrupted at random (truncation, deleted, duplicated or
swapped lines, flipped bytes, replaced tokens); the reader must not crash with a numpy or
Python error, nor emit a numerical RuntimeWarning.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import loaders
import quasistatic as q
from quasistatic.errors import FileFormatError, InputError

DATA = Path(__file__).parent / "data"
TOKENS = ["nan", "NaN", "inf", "-inf", "-1", "0", "1e308", "-1e308", "1e-300", "x", "", "99999999999", "ITEM:",
          "#", "ITEM: ATOMS", "pp", "ff", "0.5", "1", "2", "-0", "1e5", "Lattice=", '"', "T", "F", ",", "\t"]


class Bases(tuple):
    def __repr__(self):  # keep hypothesis reports short
        return "<valid sample files>"


@pytest.fixture(scope="module")
def bases(tmp_path_factory):
    """{format: (bytes of a valid file, extra reader arguments)}."""
    d = tmp_path_factory.mktemp("fuzz")
    rng = np.random.default_rng(11)
    h = np.array([[1e-2, 1e-3, 0.0], [0.0, 1e-2, 2e-3], [0.0, 0.0, 1e-2]])
    box = q.Box(h)
    p = q.Packing(box.cartesian(rng.random((8, 3))), rng.uniform(3e-4, 6e-4, 8), box)
    out = {}
    for fmt, sfx in (("lammps_dump", "dump"), ("lammps_data", "data"), ("xyz", "xyz"), ("plain", "txt")):
        path = d / f"base.{sfx}"
        loaders.write(path, p, format=fmt)
        out[fmt] = path.read_bytes()
    # a multi-frame dump with diameters and scaled coordinates: the first 2 frames of the LAMMPS sample, cut short
    lines = (DATA / "hm_compress.dump").read_text().splitlines()
    frames = [k for k, s in enumerate(lines) if s.startswith("ITEM: TIMESTEP")]
    keep = []
    for a in frames[:2]:
        hdr = lines[a:a + 9]
        hdr[3] = "12"
        keep += hdr + lines[a + 9:a + 21]
    out["lammps_dump_frames"] = ("\n".join(keep) + "\n").encode()
    out["lammps_data_lammps"] = (DATA / "tri.data").read_bytes()  # written by LAMMPS: tilts, image flags, Velocities
    out["lammps_local"] = (DATA / "hm.local").read_bytes()
    packs = {"lammps_local": loaders.read(DATA / "hm.dump")}
    yade_lines = (DATA / "yade_spheres.txt").read_text().splitlines()
    out["yade"] = ("\n".join(yade_lines[:25]) + "\n").encode()
    out["yade_interactions"] = (DATA / "yade_interactions.txt").read_bytes()
    packs["yade_interactions"] = loaders.read(DATA / "yade_spheres.txt")
    return Bases((d, out, packs))


@st.composite
def corruption(draw, data: bytes):
    ops = draw(st.lists(st.sampled_from(["truncate", "delete", "duplicate", "swap", "flip", "token"]),
                        min_size=1, max_size=3))
    for op in ops:
        lines = data.split(b"\n")
        if op == "truncate":
            data = data[:draw(st.integers(0, max(len(data) - 1, 0)))]
        elif op == "flip":
            k = draw(st.integers(0, max(len(data) - 1, 0)))
            data = data[:k] + bytes([data[k] ^ draw(st.integers(1, 255))]) + data[k + 1:] if data else data
        elif op in ("delete", "duplicate", "swap", "token") and len(lines) > 1:
            k = draw(st.integers(0, len(lines) - 1))
            if op == "delete":
                del lines[k]
            elif op == "duplicate":
                lines.insert(k, lines[k])
            elif op == "swap":
                m = draw(st.integers(0, len(lines) - 1))
                lines[k], lines[m] = lines[m], lines[k]
            else:
                toks = lines[k].split(b" ") if b"\t" not in lines[k] else lines[k].split(b"\t")
                t = draw(st.integers(0, len(toks) - 1))
                toks[t] = draw(st.sampled_from(TOKENS)).encode()
                lines[k] = b" ".join(toks)
            data = b"\n".join(lines)
    return data


def check(reader, path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        warnings.simplefilter("ignore", loaders.LoaderWarning)  # e.g. a deleted pair line: said, and valid
        try:
            result = reader(path)
        except (FileFormatError, InputError) as exc:
            assert str(exc)  # a message, naming the file for a file error
            if isinstance(exc, FileFormatError):
                assert str(path) in str(exc)
            return
    if isinstance(result, q.Packing):
        assert np.all(np.isfinite(result.positions)) and np.all(result.radii > 0)
        s = result.box.fractional(result.positions)
        assert np.all((s >= 0) & (s < 1))
    else:
        assert isinstance(result, q.ContactForces)


#: Examples per test; raise it for a long hunt: QS_FUZZ_EXAMPLES=2000 pytest tests/test_loaders_fuzz.py
FUZZ = settings(max_examples=int(os.environ.get("QS_FUZZ_EXAMPLES", 70)), deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.mark.parametrize("fmt", ["lammps_dump", "lammps_dump_frames", "lammps_data", "lammps_data_lammps", "xyz", "plain",
                                 "yade"])
@FUZZ
@given(data=st.data())
def test_corrupted_packing_files(bases, fmt, data):
    d, out, _ = bases
    blob = data.draw(corruption(out[fmt]))
    path = d / f"corrupt_{fmt}"
    path.write_bytes(blob)
    reader_fmt = next((f for f in ("lammps_dump", "lammps_data") if fmt.startswith(f)), fmt)
    check(lambda p: loaders.read(p, format=reader_fmt), path)


@pytest.mark.parametrize("fmt", ["lammps_local", "yade_interactions"])
@FUZZ
@given(data=st.data())
def test_corrupted_force_files(bases, fmt, data):
    d, out, packs = bases
    blob = data.draw(corruption(out[fmt]))
    path = d / f"corrupt_{fmt}"
    path.write_bytes(blob)
    check(lambda p: loaders.read_forces(p, packs[fmt], format=fmt), path)


@FUZZ
@given(data=st.data())
def test_corrupted_files_with_detection(bases, data):
    """Format detection on corrupted content never crashes either."""
    d, out, _ = bases
    fmt = data.draw(st.sampled_from(["lammps_dump", "lammps_data", "xyz", "plain", "yade"]))
    path = d / "corrupt_any.dat"
    path.write_bytes(data.draw(corruption(out[fmt])))
    check(loaders.read, path)
