"""Validation of the recipes against the ranges of issue 3 (slow: N = 4000, minutes each).

Run with ``pytest -m slow tests/test_md_validation.py``.  With ``QS_STUDY_DIR`` set to the
folder of a finished ``quasistatic study --n 4000 --seeds 2`` the packings are read from its
``<state>_seed<k>.h5`` files (their first, 10 kPa, member) instead of being prepared again.
The numbers obtained on this project's machine are recorded in
benchmarks/results/md_validation_n4000.md (benchmarks/md_validation.py).
"""

import os
from pathlib import Path

import pytest

from quasistatic.equilibrium import equilibrium_report

RANGES = {
    "A": ((0.634, 0.641), (5.9, 6.2)),
    "B": (None, (5.6, 6.0)),
    "C": ((0.628, 0.640), (4.3, 4.8)),
    "D": ((0.588, 0.612), (4.3, 4.8)),
}


@pytest.fixture(scope="module")
def states():
    study = os.environ.get("QS_STUDY_DIR")
    if study:
        from quasistatic.io import load_series

        return {(s, k): load_series(Path(study) / f"{s}_seed{k}.h5")[0][0] for s in "ABCD" for k in (1, 2)}
    from quasistatic.md import prepare_state

    return {(s, seed): prepare_state(s, n=4000, pressure=1e4, seed=seed, progress=False)
            for s in "ABCD" for seed in (1, 2)}


@pytest.mark.slow
@pytest.mark.parametrize("state", list("ABCD"))
@pytest.mark.parametrize("seed", [1, 2])
def test_state_in_range(states, state, seed):
    p = states[(state, seed)]
    assert p.n == 4000 and abs(p.metadata["pressure_target"] - 1e4) < 1e-6
    assert equilibrium_report(p).is_equilibrium(1e-4)
    (pr, zr) = RANGES[state]
    if pr is not None:
        assert pr[0] <= p.metadata["packing_fraction"] <= pr[1]
    assert zr[0] <= p.metadata["coordination_backbone"] <= zr[1]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_state_contrasts(states, seed):
    a, b, c, d = (states[(s, seed)].metadata for s in "ABCD")
    assert c["packing_fraction"] >= d["packing_fraction"] + 0.015  # C as dense as A, much denser than D
    assert a["coordination_backbone"] >= c["coordination_backbone"] + 1.0  # and as poorly coordinated as D
    assert d["packing_fraction"] < b["packing_fraction"] < a["packing_fraction"] + 1e-3
