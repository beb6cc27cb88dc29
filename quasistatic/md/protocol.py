"""Protocols on top of the engine: granular gas, compaction, equilibration, the recipes A–D,
isotropic compression; progress display, run log, checkpoints.

A protocol is a fixed sequence of *phases*; each phase sets the engine up once, then runs
chunks of ``check_every`` steps, checking the static state after each chunk, until its
stop condition holds.  The phase index, the steps done in it and the whole engine state
(neighbour list and springs included) go into the checkpoint, so that a resumed run
continues bit for bit: it ends in the same state as an uninterrupted one.
"""

from __future__ import annotations

import math
import numbers
import sys
import time as _time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from .. import progress
from ..box import Box
from ..contacts import MAX_RELATIVE_OVERLAP
from ..errors import ConvergenceError, InputError, LawValidityError
from ..laws import HertzMindlin, Law, is_frictionless
from ..packing import Material, Packing
from ..vocabulary import current_metadata, current_names
from .checkpoint import load_checkpoint, save_checkpoint
from .engine import Check, Engine, require_md_memory
from .layout import D_DT, P_RATECAP, P_TAU
from .random_fill import rsa_fill


@dataclass(frozen=True)
class Criteria:
    """Equilibrium criteria (docs/md.md §Equilibrium).

    force: max net force on a non-rattler / ⟨F_N⟩;  torque: max net torque / (⟨F_N⟩ ⟨d⟩);
    pressure: |σ_aa/σ*_a − 1| on stress-controlled axes (|P/P* − 1| isotropic);
    kinetic: E_kin / E_elastic (kinetic energy of the non-rattlers' peculiar motion over the
    elastic energy stored in the contacts).
    """

    force: float = 1e-4
    torque: float = 1e-4
    pressure: float = 1e-4
    kinetic: float = 1e-8

    def __post_init__(self):
        for f in fields(self):
            check_setting(f.name, getattr(self, f.name), f"Criteria.{f.name}", _POSITIVE)

    def errors(self, c: Check, target: float) -> dict:
        """Each measure divided by its tolerance (≤ 1 means satisfied)."""
        return {
            "force": c.force_residual / self.force,
            "torque": c.torque_residual / self.torque,
            "pressure": abs(c.pressure / target - 1.0) / self.pressure,
            "kinetic": c.kinetic / self.kinetic,
        }


@dataclass(frozen=True)
class Settings:
    """Numerical parameters of the protocols (defaults: docs/md.md).

    dt_fraction: step = dt_fraction × τ_c (τ_c collision time at force P⟨d⟩²);
    zeta: normal damping (fraction of critical) of frictionless phases: strong, so that a
    frictionless assembly does not crystallise; zeta_frictional: that of phases with
    friction: weak, more elastic collisions give denser frictional states (docs/md.md);
    skin: neighbour-list skin / ⟨d⟩;
    phi_gas: solid fraction of the initial granular gas;
    gas_speed: r.m.s. speed of its random initial velocities, in ⟨d⟩/√(m/(P d)) (0: at rest);
    inertia_gas: rate cap (as an inertia number I = ε̇ √(m/(P d))) while Φ < phi_dense;
    inertia: rate cap of the compaction once Φ ≥ phi_dense, and of the equilibration;
    tau: response time of the stress controller, in inertial times (floored at twice the
    sound-crossing time of the cell, see integrate.control_rates), frictionless phases;
    tau_frictional: the same with friction — a slower approach to the target pressure
    gives denser frictional states (docs/md.md, validation), a frictionless assembly
    hardly depends on it;
    far_pressure: while P < far_pressure × P* a compaction runs at its rate cap (the
    modulus-based gain is meant for a connected network near its target: in a gas or a
    forming network the affine modulus of transient collisions throttled the rate by one
    to two orders of magnitude, more so in larger cells);
    mix_time: duration of the constant-volume mixing of state C, in units of the
    time a grain at the mixing speed needs to cross the dilation gap;
    check_every: steps between static checks; max_inertial_times: cap of a phase.
    """

    dt_fraction: float = 0.04
    zeta: float = 0.98
    zeta_frictional: float = 0.05
    skin: float = 0.15
    phi_gas: float = 0.30
    gas_speed: float = 0.3
    phi_dense: float = 0.50
    inertia_gas: float = 0.05
    inertia: float = 1e-3
    tau: float = 0.05
    tau_frictional: float = 1.0
    fire_dt_max: float = 2.0
    mix_time: float = 20.0
    far_pressure: float = 0.5
    check_every: int = 200
    max_inertial_times: float = 3000.0
    criteria: Criteria = field(default_factory=Criteria)

    def __post_init__(self):
        for f in fields(self):
            if f.name != "criteria":
                check_setting(f.name, getattr(self, f.name))
        if not isinstance(self.criteria, Criteria):
            raise InputError(f"Settings.criteria must be a Criteria, got {type(self.criteria).__name__}")

    def to_dict(self) -> dict:
        return asdict(self)


_POSITIVE = (0.0, math.inf, False, False)
#: range of each Settings field: (low, high, low included, high included)
SETTING_RANGES = {
    "dt_fraction": (0.0, 0.5, False, True),  # velocity Verlet turns unstable near 0.64 τ_c
    "zeta": (0.0, 1.0, True, False),  # fractions of critical damping
    "zeta_frictional": (0.0, 1.0, True, False),
    "skin": (0.0, 1.0, False, True),  # in mean diameters: a larger skin lists (nearly) all pairs
    "phi_gas": (0.0, 0.35, False, True),  # random sequential addition jams near 0.38
    "gas_speed": (0.0, math.inf, True, False),
    "phi_dense": (0.0, 1.0, False, False),
    "inertia_gas": (0.0, 1.0, False, True),  # inertia numbers: I > 1 is no compaction, a collision
    "inertia": (0.0, 1.0, False, True),
    "tau": _POSITIVE,
    "tau_frictional": _POSITIVE,
    "fire_dt_max": (1.0, math.inf, True, False),  # FIRE lets the step grow from the reference step
    "mix_time": _POSITIVE,
    "far_pressure": (0.0, 1.0, True, True),
    "check_every": (1, 10**9, True, True),
    "max_inertial_times": _POSITIVE,
}


def check_setting(name: str, value, label: str | None = None, bounds=None) -> None:
    """Raise InputError unless ``value`` is a number (an integer for check_every) in the
    range of the Settings field ``name`` (:data:`SETTING_RANGES`, or ``bounds``); the
    message names ``label`` (default ``Settings.<name>``; the CLI gives its option)."""
    label = label or f"Settings.{name}"
    lo, hi, lo_in, hi_in = SETTING_RANGES[name] if bounds is None else bounds
    kind = numbers.Integral if name == "check_every" else numbers.Real
    if isinstance(value, bool) or not isinstance(value, kind):
        what = "an integer" if kind is numbers.Integral else "a number"
        raise InputError(f"{label} must be {what}, got {value!r}")
    ok = (value >= lo if lo_in else value > lo) and (value <= hi if hi_in else value < hi)
    if not ok:  # NaN fails both comparisons
        interval = f"{'[' if lo_in else '('}{lo:g}, {hi:g}{']' if hi_in else ')'}"
        raise InputError(f"{label} must lie in {interval}, got {value!r}")


class Progress:
    """What an MD run shows on stderr: the bar of its protocol (compress over its pressures,
    triaxial to its final strain; quasistatic.progress, on a terminal only), its notes
    (protocol changes, also in logs), and one status line every ``interval`` seconds
    (P/P*, Φ, z, unbalanced force).  ``lines``: those status lines, by default only when
    no bar is drawn (a log keeps them, a terminal shows the bar instead); True: always."""

    def __init__(self, enabled: bool = True, interval: float = 2.0, stream=None, lines: bool | None = None):
        self.enabled = bool(enabled)
        self.interval = interval
        self.stream = sys.stderr if stream is None else stream
        self.lines = lines
        self._last = -math.inf
        self._t0 = _time.monotonic()
        self.current = None  # the bar being drawn (progress.Bar), or None
        if self.enabled:
            progress.compile_notice(stream=self.stream)

    def bar(self, total: float, desc: str, unit: str) -> progress.Bar:
        """The run's bar (one at a time): its status lines are written above it."""
        self.current = progress.bar(total, desc, unit=unit, stream=self.stream, quiet=not self.enabled)
        return self.current

    def note(self, message: str) -> None:
        """One line about the run (a protocol change), unless disabled."""
        if self.current is not None and self.current.enabled:
            self.current.write(message)
        else:
            progress.note(message, stream=self.stream, quiet=not self.enabled)

    def __call__(self, phase: str, eng: Engine, c: Check, target: float, force: bool = False) -> None:
        now = _time.monotonic()
        drawing = self.current is not None and self.current.enabled
        shown = self.enabled and (not drawing if self.lines is None else self.lines)
        if not shown or (not force and now - self._last < self.interval):
            return
        self._last = now
        line = (f"[{now - self._t0:7.1f}s] {phase:<14s} step {eng.step:>9d}  P/P*={c.pressure / target:9.6f}  "
                f"Phi={c.phi:.5f}  z={c.z:5.3f}  z*={c.zstar:5.3f}  |F|res={c.force_residual:8.2e}  "
                f"|T|res={c.torque_residual:8.2e}  Ek/Eel={c.kinetic:8.1e}")
        if self.current is not None and self.current.enabled:
            self.current.write(line)
        else:
            self.stream.write(line + "\n")
            self.stream.flush()


_LOG_FIELDS = ("phase", "step", "time", "p_ratio", "packing_fraction", "coordination", "coordination_backbone",
               "force_residual", "torque_residual", "kinetic", "dt")


def _current_names(st: dict) -> dict:
    """A checkpoint (or shared stage) written before the quantities had their one names
    (quasistatic.vocabulary) with those names: its identity, log columns and saved states."""
    out = dict(st)
    if "meta" in out:
        out["meta"] = current_names(out["meta"], recursive=False)
    out["log"] = current_names(out["log"], recursive=False)
    for k, v in out.get("results", {}).items():
        if isinstance(v, Packing) and current_metadata(v.metadata).keys() != v.metadata.keys():
            out["results"] = {**out["results"], k: replace(v, metadata=current_metadata(v.metadata))}
    return out


class Run:
    """A protocol in progress: engine, phase bookkeeping, log, progress and checkpoints."""

    def __init__(self, engine: Engine | None, settings: Settings, *, progress=True, checkpoint=None,
                 checkpoint_interval: float = 60.0, final_frictionless: bool = False, meta: dict | None = None):
        self.engine = engine
        self.settings = settings
        self.progress = progress if isinstance(progress, Progress) else Progress(bool(progress))
        self.checkpoint = Path(checkpoint) if checkpoint else None
        if isinstance(checkpoint_interval, bool) or not isinstance(checkpoint_interval, numbers.Real) \
                or not checkpoint_interval >= 0:
            raise InputError(f"checkpoint_interval must be a number of seconds >= 0, got {checkpoint_interval!r}")
        self.checkpoint_interval = float(checkpoint_interval)
        self.final_frictionless = final_frictionless
        self.meta = dict(meta or {})
        self.log = {k: [] for k in _LOG_FIELDS}
        self.phase_names: list[str] = []
        self.phase = -1  # index of the phase being run
        self.resume_phase = -1
        self.resume_steps = 0
        self.resume_setup = False  # True: the resume phase starts afresh (after a shared stage)
        self.last_check: Check | None = None
        self._last_ckpt = _time.monotonic()
        self.results: dict = {}
        self._cpu0 = _time.process_time()
        self._cpu_before = 0.0  # CPU seconds of earlier processes (checkpoint, shared stage)
        if self.checkpoint is not None and self.checkpoint.exists():
            self._resume()

    @property
    def cpu_seconds(self) -> float:
        """CPU seconds of the run so far, over all the processes that made it (the work lost
        after a process's last checkpoint is not counted: it is redone)."""
        return self._cpu_before + _time.process_time() - self._cpu0

    # --------------------------------------------------------------- checkpoints
    def _resume(self) -> None:
        st = _current_names(load_checkpoint(self.checkpoint))
        if st["meta"] != self.meta:
            raise InputError(
                f"{self.checkpoint}: checkpoint belongs to another run ({st['meta']}); remove it or change the path"
            )
        self.engine = Engine.from_state_dict(st["engine"])
        self.log = {k: list(v) for k, v in st["log"].items()}
        self.resume_phase = int(st["phase"])
        self.resume_steps = int(st["phase_steps"])
        self.results = dict(st.get("results", {}))
        self._cpu_before = float(st.get("cpu_seconds", 0.0))

    def stage_dict(self) -> dict:
        """The run between two phases (engine and log): what :meth:`start_after` continues from."""
        return {"engine": self.engine.state_dict(), "phases": self.phase + 1, "log": self.log,
                "results": self.results, "cpu_seconds": self.cpu_seconds}

    def start_after(self, stage: dict) -> None:
        """Continue from a :meth:`stage_dict` of a run whose first ``stage['phases']`` phases
        are this run's: those are skipped, the next one starts with its set-up."""
        stage = _current_names(stage)
        self.engine = Engine.from_state_dict(stage["engine"])
        self.log = {k: list(v) for k, v in stage["log"].items()}
        self.resume_phase = int(stage["phases"])
        self.resume_steps = 0
        self.resume_setup = True
        self.results = dict(stage.get("results", {}))
        self._cpu_before += float(stage.get("cpu_seconds", 0.0))

    def save_checkpoint(self, phase_steps: int) -> None:
        if self.checkpoint is None:
            return
        save_checkpoint(self.checkpoint, {
            "meta": self.meta, "engine": self.engine.state_dict(), "phase": self.phase,
            "phase_steps": phase_steps, "log": self.log, "results": self.results, "cpu_seconds": self.cpu_seconds,
        })
        self._last_ckpt = _time.monotonic()

    # --------------------------------------------------------------- phases
    def begin(self, name: str) -> tuple[bool, int]:
        """Enter the next phase; returns (run its set-up?, steps already done in it), or
        (False, −1) when a resumed run has already completed it."""
        self.phase += 1
        self.phase_names.append(name)
        if self.phase < self.resume_phase:
            return False, -1
        if self.phase == self.resume_phase:
            return self.resume_setup, self.resume_steps
        return True, 0

    def loop(self, name: str, target: float, stop, max_steps: int, steps_done: int = 0,
             best_of=None) -> Check:
        """Run chunks until ``stop(check, steps_done_in_phase)``; ConvergenceError (with the best state) past max_steps."""
        eng = self.engine
        s = self.settings
        best, best_score, best_pack = None, math.inf, None
        done = steps_done
        while True:
            c = eng.check(self.final_frictionless)
            check_law_validity(eng, c, name, target)
            self._record(name, c, target)
            self.progress(name, eng, c, target)
            if stop(c, done):
                self.progress(name, eng, c, target, force=True)
                self.last_check = c
                return c
            if best_of is not None:
                score = best_of(c)
                if score < best_score:
                    best_score, best = score, c
                    best_pack = eng.to_packing()
            if done >= max_steps:
                err = ConvergenceError(
                    f"md phase {name!r} did not converge in {done} steps ({s.max_inertial_times:g} inertial times): "
                    f"P/P* = {c.pressure / target:.6f}, force residual {c.force_residual:.2e}, torque residual "
                    f"{c.torque_residual:.2e}, Ek/Eel = {c.kinetic:.1e} (criteria {asdict(s.criteria)}); "
                    "the best state reached is attached"
                )
                err.packing = best_pack if best_pack is not None else eng.to_packing()
                err.check = best if best is not None else c
                err.log = {k: np.asarray(v) for k, v in self.log.items()}
                raise err
            eng.run(s.check_every)
            done += s.check_every
            if self.checkpoint is not None and _time.monotonic() - self._last_ckpt >= self.checkpoint_interval:
                self.save_checkpoint(done)

    def _record(self, name, c: Check, target):
        lg = self.log
        lg["phase"].append(self.phase)
        lg["step"].append(self.engine.step)
        lg["time"].append(self.engine.time)
        lg["p_ratio"].append(c.pressure / target)
        lg["packing_fraction"].append(c.phi)
        lg["coordination"].append(c.z)
        lg["coordination_backbone"].append(c.zstar)
        lg["force_residual"].append(c.force_residual)
        lg["torque_residual"].append(c.torque_residual)
        lg["kinetic"].append(c.kinetic)
        lg["dt"].append(float(self.engine.dyn[D_DT]))

    def log_arrays(self) -> dict:
        return {k: np.asarray(v) for k, v in self.log.items()}


# =============================================================================== helpers
def check_law_validity(eng: Engine, c: Check, phase: str, target: float, strain: float | None = None) -> None:
    """Raise LawValidityError when a contact of the checked state ``c`` overlaps beyond the
    contact law's validity range, h/(R_i+R_j) > contacts.MAX_RELATIVE_OVERLAP: the limit the
    analysis applies to a packing it reads (a run carried past it would save a state that
    no command accepts).  Called at every check of every phase; the message gives the
    pressure (and the axial ``strain`` of a triaxial test) at which the law broke."""
    if not c.max_overlap > MAX_RELATIVE_OVERLAP:
        return
    at = f"P = {c.pressure:.3g} Pa (target {target:.3g} Pa)"
    if strain is not None and math.isfinite(strain):
        at += f", axial strain eps_a = {strain:.4g}"
    law = eng.law
    params = ", ".join(f"{k} = {v:g}" for k, v in law.to_dict().items() if k != "name")
    raise LawValidityError(
        f"md phase {phase!r}: contact overlap h/(R_i+R_j) = {c.max_overlap:.3g} exceeds the validity limit "
        f"{MAX_RELATIVE_OVERLAP:g} of the contact law ({law.name}: {params}) at {at}; the law cannot carry "
        "this load: lower the pressure (or the strain) or use a stiffer material",
        overlap=c.max_overlap, pressure=c.pressure, target=target, strain=strain,
    )


#: lower bound of the mean contact force over P ⟨d⟩²: ⟨F⟩ = π ⟨d⟩² P / (Φ z) to first order,
#: and Φ z stays below ~12.6 (Φ < 0.9, z < 14) in any packing within the law's overlaps
MEAN_FORCE_FLOOR = 0.2


def check_target_pressure(law: Law, pressure: float, diameter: float, phase: str) -> None:
    """Refuse up front a target ``pressure`` that no packing of grains of mean ``diameter``
    can carry within the law: even the least mean contact force it implies
    (MEAN_FORCE_FLOOR × P d²) would overlap beyond MAX_RELATIVE_OVERLAP.  (A compaction
    towards it would cross the limit within one check interval, or collapse the cell.)
    Targets nearer the limit are caught by :func:`check_law_validity` during the run."""
    rel = float(law.overlap_for_force(MEAN_FORCE_FLOOR * pressure * diameter**2, 0.25 * diameter)) / diameter
    if not rel <= MAX_RELATIVE_OVERLAP:
        raise LawValidityError(
            f"md phase {phase!r}: target pressure {pressure:.3g} Pa is beyond the contact law "
            f"({law.name}): a mean contact force of {MEAN_FORCE_FLOOR:g} P d^2 alone would overlap by "
            f"h/(R_i+R_j) = {rel:.3g}, above the validity limit {MAX_RELATIVE_OVERLAP:g}; lower the pressure or use a "
            "stiffer material", overlap=rel, pressure=math.nan, target=pressure,
        )


def _rng(seed):
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def random_gas(n: int, phi: float, diameter: float, rng=None, density: float = 2500.0,
               law: Law | None = None) -> Packing:
    """N monodisperse spheres at non-overlapping random positions (random sequential
    addition) in a cubic periodic cell at solid fraction ``phi`` (≤ 0.35)."""
    if n < 2:
        raise InputError(f"n must be at least 2, got {n}")
    if not 0 < phi <= 0.35:
        raise InputError(f"gas solid fraction must lie in (0, 0.35] (random addition jams near 0.38), got {phi}")
    rng = _rng(rng)
    r = 0.5 * diameter
    side = (n * 4.0 / 3.0 * math.pi * r**3 / phi) ** (1.0 / 3.0)
    if side <= 2.2 * diameter:
        raise InputError(f"n = {n} grains make a cell of side {side / diameter:.2f} d; use n ≥ 20")
    H = np.eye(3) * side
    s = np.zeros((n, 3))
    rad = np.full(n, r)
    nc = np.full(3, max(1, int(side / diameter)), np.int64)
    placed = 0
    for _ in range(200):
        cand = rng.random((4 * n, 3))
        placed = rsa_fill(s, rad, H, cand, placed, n, nc)
        if placed == n:
            break
    else:  # pragma: no cover - not reached for phi ≤ 0.35
        raise ConvergenceError(f"random addition placed only {placed} of {n} grains at phi = {phi}")
    law = HertzMindlin() if law is None else law
    return Packing(s * side, rad, Box(H), Material(law, density, "glass"), {"made_by": "quasistatic.md.random_gas"})


def _tau(s: Settings, law: Law) -> float:
    return s.tau if is_frictionless(law) else s.tau_frictional


def _zeta(s: Settings, law: Law) -> float:
    return s.zeta if is_frictionless(law) else s.zeta_frictional


def _dt(eng: Engine, s: Settings, pressure: float) -> float:
    return s.dt_fraction * eng.collision_time(pressure)


def _equilibrium_stop(s: Settings, target: float):
    return lambda c, done: all(v <= 1.0 for v in s.criteria.errors(c, target).values())


def _score(s: Settings, target: float):
    return lambda c: max(s.criteria.errors(c, target).values())


def _pressure_phase(run: Run, name: str, pressure: float, law: Law, zeta: float, fire: bool, inertia: float):
    """Start (or resume) phase ``name`` under isotropic pressure control at ``pressure`` (Pa):
    law, damping ``zeta``, time step, FIRE on or off, rate cap ``inertia`` / τ_i, set when the
    phase starts.  (engine, τ_i, steps done, step cap), or None if the phase is already done."""
    s = run.settings
    setup, done = run.begin(name)
    if done < 0:
        return None
    eng = run.engine
    check_target_pressure(law, pressure, eng.mean_diameter, name)
    ti = eng.inertial_time(pressure)
    if setup:
        eng.set_law(law)
        eng.set_damping(zeta)
        eng.set_dt(_dt(eng, s, pressure))
        if fire:
            eng.set_fire(True, s.fire_dt_max)
        else:
            eng.set_fire(False)
        eng.set_pressure_control(pressure, _tau(s, law) * ti, inertia / ti)
    return eng, ti, done, int(s.max_inertial_times * ti / eng.dt)


def compact(run: Run, name: str, pressure: float, law: Law, *, zeta: float | None = None) -> Check:
    """Damped MD under isotropic pressure control until P ≈ P* (loosely): gas phase with the
    fast rate cap while Φ < phi_dense, then the quasi-static cap."""
    s = run.settings
    phase = _pressure_phase(run, name, pressure, law, _zeta(s, law) if zeta is None else zeta, False, s.inertia_gas)
    if phase is None:
        return run.last_check
    eng, ti, done, max_steps = phase

    def stop(c: Check, done: int) -> bool:
        # switch the rate cap when the assembly gets dense; far from the target pressure,
        # compress at the cap (no modulus-based gain, no sound-crossing floor).  Both depend
        # on the current state only, so a resumed run continues bit for bit.
        if c.phi >= s.phi_dense:
            eng.par[P_RATECAP] = s.inertia / ti
        far = c.pressure < s.far_pressure * pressure
        eng.par[P_TAU] = 1e-9 * ti if far else _tau(s, law) * ti
        eng.control_floor = 0.0 if far else eng.CONTROL_FLOOR
        # time step follows the overlaps
        eng.set_dt(_dt(eng, s, pressure))
        return abs(c.pressure / pressure - 1.0) < 0.02 and c.kinetic < 1e-2
    return run.loop(name, pressure, stop, max_steps, done)


def equilibrate(run: Run, name: str, pressure: float, law: Law) -> Check:
    """FIRE-assisted damped MD under pressure control until all criteria hold."""
    s = run.settings
    phase = _pressure_phase(run, name, pressure, law, _zeta(s, law), True, s.inertia)
    if phase is None:
        return run.last_check
    eng, ti, done, max_steps = phase
    c = run.loop(name, pressure, _equilibrium_stop(s, pressure), max_steps, done, best_of=_score(s, pressure))
    eng.set_fire(False)
    return c



# ------------------------------------------------------------- assembly by minimisation
#: the frictionless assembly protocols of A and C: "compaction" (damped MD under pressure
#: control from the gas to the target pressure) and "minimisation" (the gas compressed fast
#: far above jamming, then decompression steps at fixed cell, each followed by an energy
#: minimisation (FIRE), bracketing the volume where P = P*; docs/md.md)
ASSEMBLY_PROTOCOLS = ("compaction", "minimisation")
#: solid fraction the gas is compressed to, fast, before the first minimisation: well above
#: the jamming of monodisperse spheres (Φ_J ≈ 0.64; the recipes make equal spheres); the
#: compression stops at the first check past it.  Started near jamming instead (0.635),
#: the minimised states are looser at N = 1000 but the search is slow at N = 4000 (docs/md.md)
MINIMISATION_START_PHI = 0.66
#: when a minimised state is below the target with none above it yet, the next volume is
#: this much denser (in Φ), by a homothety
MINIMISATION_COMPRESSION_STEP = 0.01
#: overlap h/⟨d⟩ at the force P ⟨d⟩² of the pressure that sets the fast compression's
#: rate and time step (5e-3: 9 MPa for glass, the pressure of Φ ≈ 0.65), at least the target
MINIMISATION_START_OVERLAP = 5e-3
#: strain rate of the fast compression, as an inertia number at its pressure (0.16 at
#: 10 kPa for glass: a quench); its strain between two checks (200 steps, about one
#: inertial time at that pressure) sets the overshoot: Φ ≈ 0.66 at the first check past it
MINIMISATION_INERTIA = 0.005
#: a minimisation at fixed cell above the window has converged when the force residual and
#: E_kin/E_el are below these (its pressure is then known to a few per cent); one within
#: the window, handed to the pressure-controlled equilibration, below the _LAST ones.  At
#: N = 1000 (ζ = 0.98) the equilibration after a state at 1e-3 took 4-8e3 steps, after one at 1e-2
#: 6e4 or more, and a minimisation carried on at fixed cell to the run's criteria 9e4
MINIMISATION_FORCE = 1e-2
MINIMISATION_KINETIC = 1e-4
MINIMISATION_FORCE_LAST = 1e-3
MINIMISATION_KINETIC_LAST = 1e-6
#: a minimised state with P* / w ≤ P ≤ w P* is handed to the pressure-controlled equilibration;
#: a minimisation whose pressure drops below P* / w stops: the volume is too large
MINIMISATION_WINDOW = 2.0
#: normal damping of the minimisations: none, FIRE's quench is their dissipation (with the
#: frictionless phases' ζ = 0.98 they cost 1.3-2.7 x more at N = 4000, Φ 0.001 denser)
MINIMISATION_ZETA = 0.0
#: cap on the number of decompression steps
MINIMISATION_MAX_STEPS = 40


def check_assembly_protocol(value, label: str = "assembly_protocol") -> str:
    """The assembly protocol's name, or InputError naming ``label``."""
    if not isinstance(value, str) or value not in ASSEMBLY_PROTOCOLS:
        raise InputError(f"{label} must be one of {', '.join(map(repr, ASSEMBLY_PROTOCOLS))}, got {value!r}")
    return value


def minimisation_start_pressure(law: Law, pressure: float, diameter: float) -> float:
    """Pressure (Pa) that sets the rate and time step of the fast compression: that of the
    overlap MINIMISATION_START_OVERLAP at force P ⟨d⟩², at least ``pressure``."""
    p = float(law.normal_force(MINIMISATION_START_OVERLAP * diameter, 0.25 * diameter)) / diameter**2
    return max(p, float(pressure))


def fast_compression(run: Run, name: str, pressure: float, law: Law) -> Check | None:
    """Damped MD compressing the cell at the constant rate MINIMISATION_INERTIA (inertia number
    at ``pressure``) until Φ ≥ MINIMISATION_START_PHI (not an equilibrium: the pressure of a
    fast compression is dynamic, a state stopped when it reaches a pressure unjams when
    minimised).  A prescribed rate, not the pressure controller: the controller sees the
    viscous stress of the damped collisions too, which at this rate is as large as the
    elastic one and would hold the cell back."""
    s = run.settings
    setup, done = run.begin(name)
    if done < 0:
        return run.last_check
    eng = run.engine
    ti = eng.inertial_time(pressure)
    if setup:
        eng.set_law(law)
        eng.set_damping(_zeta(s, law))
        eng.set_dt(_dt(eng, s, pressure))
        eng.set_fire(False)
        rate = MINIMISATION_INERTIA / ti
        eng.set_axis_control(np.zeros(3), np.zeros(3, bool), np.full(3, -rate), ti, rate)

    def stop(c: Check, done: int) -> bool:
        eng.set_dt(_dt(eng, s, pressure))  # the step follows the overlaps
        return c.phi >= MINIMISATION_START_PHI
    return run.loop(name, pressure, stop, int(s.max_inertial_times * ti / eng.dt), done)


def _minimisation_control() -> dict:
    """The decompression search's state (kept in Run.results: checkpointed)."""
    return {"phases": 0, "accepted": False, "jammed": None, "above": [], "below": None, "history": []}


def _jamming_estimate(ctl: dict, eng: Engine, law: Law) -> float:
    """Φ_J estimated from the jammed states above P*: P^(2/3) linear in Φ (Hertz,
    P ∝ (Φ − Φ_J)^(3/2)) through the last two; from one, the affine estimate
    Φ_J = Φ (1 − 3 h/⟨d⟩), h the overlap of the mean force."""
    above = ctl["above"]
    if len(above) >= 2:
        (phi1, p1, _), (phi2, p2, _) = above[-2], above[-1]
        y1, y2 = p1 ** (2.0 / 3.0), p2 ** (2.0 / 3.0)
        if y1 > y2 and phi1 > phi2:
            return phi2 - y2 * (phi1 - phi2) / (y1 - y2)
    phi, _, fmean = above[-1]
    d = eng.mean_diameter
    h = float(law.overlap_for_force(fmean, 0.25 * d))
    return phi * (1.0 - 3.0 * h / d)


def minimise_to_pressure(run: Run, pressure: float, law: Law) -> None:
    """Decompression steps at fixed cell from the fast compression's state, each followed by
    a FIRE minimisation, until a minimised state has P*/w ≤ P ≤ w P* (w = MINIMISATION_WINDOW).
    The next volume: P^(2/3) extrapolated linearly in Φ from the jammed states above P*; a
    minimisation ending below P*/w returns to the last jammed state and bisects."""
    s = run.settings
    k = 0
    while True:
        ctl = run.results.get("minimisation") or _minimisation_control()
        run.results["minimisation"] = ctl
        if ctl["accepted"] and k >= ctl["phases"]:
            return
        if k >= MINIMISATION_MAX_STEPS:
            raise ConvergenceError(
                f"minimisation: no state within a factor {MINIMISATION_WINDOW:g} of P* = {pressure:.3g} Pa after "
                f"{k} decompression steps (history {ctl['history']})")
        name = f"minimise {k}"
        setup, done = run.begin(name)
        k += 1
        if done < 0:
            continue
        eng = run.engine
        if setup:
            if not ctl["above"] and ctl["history"]:  # unjammed, and no jammed state yet: denser
                eng.scale_positions((eng.phi / (eng.phi + MINIMISATION_COMPRESSION_STEP)) ** (1.0 / 3.0))
            elif ctl["above"]:
                if ctl["history"][-1]["result"] == "below":  # back to the last jammed state
                    old = eng
                    eng = run.engine = Engine.from_state_dict(ctl["jammed"])
                    eng.step, eng.time, eng.n_rebuilds = old.step, old.time, old.n_rebuilds
                phi_a, p_a = ctl["above"][-1][:2]
                phi_j = _jamming_estimate(ctl, eng, law)
                target = phi_j + (phi_a - phi_j) * (pressure / p_a) ** (2.0 / 3.0)
                lo = ctl["below"]
                if lo is not None and not target > lo:
                    target = 0.5 * (lo + phi_a)
                if not target < phi_a:  # pragma: no cover - p_a > w P* makes the estimate smaller
                    target = phi_a
                eng.scale_positions((eng.phi / target) ** (1.0 / 3.0))
            eng.set_law(law)
            eng.set_damping(MINIMISATION_ZETA)
            eng.set_fixed_cell()
            eng.set_dt(_dt(eng, s, pressure))
            eng.set_fire(True, s.fire_dt_max)

        def stop(c: Check, done: int) -> bool:
            ratio = c.pressure / pressure
            if ratio < 1.0 / MINIMISATION_WINDOW:
                return True
            if ratio > MINIMISATION_WINDOW:  # a state to decompress from: its pressure is enough
                return c.force_residual <= MINIMISATION_FORCE and c.kinetic <= MINIMISATION_KINETIC
            return c.force_residual <= MINIMISATION_FORCE_LAST and c.kinetic <= MINIMISATION_KINETIC_LAST
        ti = eng.inertial_time(pressure)
        c = run.loop(name, pressure, stop, int(s.max_inertial_times * ti / eng.dt), done)
        ctl = dict(run.results["minimisation"])
        ratio = c.pressure / pressure
        if ratio < 1.0 / MINIMISATION_WINDOW:
            result = "below"
            ctl["below"] = c.phi if ctl["below"] is None else max(ctl["below"], c.phi)
        elif ratio > MINIMISATION_WINDOW:
            result = "above"
            ctl["above"] = ctl["above"] + [[c.phi, c.pressure, c.mean_normal_force]]
            ctl["jammed"] = run.engine.state_dict()
            ctl["below"] = None if ctl["below"] is not None and ctl["below"] >= c.phi else ctl["below"]
        else:
            result = "accepted"
            ctl["accepted"] = True
        ctl["history"] = ctl["history"] + [{"phi": c.phi, "p_ratio": ratio, "steps": int(run.engine.step),
                                            "result": result}]
        ctl["phases"] = k
        run.results["minimisation"] = ctl
        eng.set_fire(False)


def mix(run: Run, name: str, dilation: float, pressure: float, rng) -> None:
    """State C: homothety of ratio ``dilation`` on the positions (all contacts open), then
    frictionless elastic collisions at constant volume for ``mix_time`` gap-crossing times,
    starting from random velocities; velocities are zeroed at the end."""
    s = run.settings
    setup, done = run.begin(name)
    if done < 0:
        return
    eng = run.engine
    d = eng.mean_diameter
    # mixing speed: impact energy ½ m v² equal to the elastic energy (2/5) F h at F = P d²,
    # so that collisions are resolved by the step of the compaction at P
    law = eng.law
    rs = 0.25 * d
    h = float(law.overlap_for_force(pressure * d * d, rs))
    vmix = math.sqrt(2.0 * 0.4 * pressure * d * d * h / float(eng.mass.mean()))
    gap = (dilation - 1.0) * d
    if setup:
        eng.scale_positions(dilation)
        eng.set_law(law.with_friction(0.0))
        eng.set_damping(0.0)
        eng.set_fire(False)
        eng.set_fixed_cell()
        eng.set_dt(_dt(eng, s, pressure))
        v = rng.normal(size=(eng.n, 3))
        v -= v.mean(axis=0)
        v *= vmix / math.sqrt(np.mean(np.sum(v * v, axis=1)))
        eng.v[:] = v
        eng.w[:] = 0.0
    nsteps_total = int(math.ceil(s.mix_time * gap / vmix / eng.dt))
    run.loop(name, pressure, lambda c, k: k >= nsteps_total, nsteps_total + s.check_every, done)
    eng.v[:] = 0.0
    eng.w[:] = 0.0
    eng.rebuild()


# =============================================================================== recipes
STATES = {"A": 0.0, "B": 0.02, "C": 0.0, "D": 0.3}


def prepare_state(state: str = "A", *, n: int = 4000, pressure: float = 1e4, seed=0, mu: float = 0.3,
                  material: Material | None = None, diameter: float = 1e-3, settings: Settings | None = None,
                  progress=True, checkpoint=None, checkpoint_interval: float = 60.0,
                  return_run: bool = False, assembly=None, assembly_protocol: str = "compaction",
                  **overrides) -> Packing:
    """An equilibrated isotropic packing made by recipe A, B, C or D (docs/science.md §3).

    A: frictionless assembly; B: μ0 = 0.02; C: A dilated ×1.005, mixed at constant volume,
    recompressed with μ; D: μ0 = μ.  Final friction ``mu`` (0.3), pressure ``pressure``
    (Pa), ``n`` glass beads of diameter ``diameter`` (m; results scale-free).  Deterministic
    for a ``seed``.  ``checkpoint``: a path; an existing checkpoint of the same run is
    resumed.  ``assembly`` (A and C only): a path for the frictionless assembly the two
    recipes share (compaction and equilibration with μ0 = 0, same seed): continued from when
    it holds that stage of the same run, written when this run passes it; the packing is
    the same bit for bit either way.  ``assembly_protocol`` (A and C): "compaction" (damped
    MD under pressure control from the gas) or "minimisation" (the gas compressed fast far
    above jamming, then decompression steps at fixed cell each followed by a FIRE
    minimisation, until P ≈ P*; docs/md.md); both end with the same pressure-controlled
    equilibration.  Raises ConvergenceError (``.packing`` = best state) if the criteria are
    not met.
    """
    state = str(state).upper()
    if state not in STATES:
        raise InputError(f"state must be one of A, B, C, D, got {state!r}")
    if isinstance(n, bool) or not isinstance(n, numbers.Integral):
        raise InputError(f"n must be an integer, got {n!r}")
    n = int(n)
    if n < 20:
        raise InputError(f"n must be at least 20, got {n}")
    require_md_memory(n)
    if not (pressure > 0 and math.isfinite(pressure)):
        raise InputError(f"pressure must be positive, got {pressure!r}")
    material = Material.glass() if material is None else material
    final_law = material.law.with_friction(mu)
    s = Settings() if settings is None else settings
    if overrides:
        s = replace(s, **overrides)
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise InputError(f"seed must be a non-negative integer (it is recorded and names the checkpoint run), "
                         f"got {seed!r}")
    seed = int(seed)
    check_assembly_protocol(assembly_protocol)
    minimising = assembly_protocol == "minimisation"
    if minimising and state not in ("A", "C"):
        raise InputError(f"assembly_protocol 'minimisation' is a frictionless assembly (states A and C), "
                         f"not state {state}")
    meta = {"state": state, "n": n, "pressure": float(pressure), "seed": seed, "mu": float(mu),
            "diameter": float(diameter), "settings": s.to_dict(), "material": material.to_dict()}
    if minimising:  # runs of the compaction keep the identity they had before the option
        meta["assembly_protocol"] = assembly_protocol
        p_start = minimisation_start_pressure(final_law.with_friction(0.0), float(pressure), float(diameter))
    t0 = _time.process_time()
    run = Run(None, s, progress=progress, checkpoint=checkpoint, checkpoint_interval=checkpoint_interval,
              final_frictionless=is_frictionless(final_law), meta=meta)
    shared = _assembly(assembly, state, meta)
    if shared is not None and run.engine is None and shared.exists():
        stage = load_checkpoint(shared)
        if stage.get("meta") != _assembly_meta(meta):
            raise InputError(f"{shared}: assembly belongs to another run ({stage.get('meta')}); "
                             "remove it or change the path")
        run.start_after(stage)
        meta_extra = {"assembly": f"continued from {shared}"}
    else:
        meta_extra = {}
    rng_gas, rng_mix = (np.random.default_rng(x) for x in np.random.SeedSequence(seed).spawn(2))
    if run.engine is None:
        gas = random_gas(n, s.phi_gas, diameter, rng_gas, material.density, final_law)
        run.engine = Engine.from_packing(gas, skin=s.skin * diameter)
        if s.gas_speed > 0:
            eng = run.engine
            v = rng_gas.normal(size=(n, 3))
            v -= v.mean(axis=0)
            v *= s.gas_speed * diameter / eng.inertial_time(pressure) / math.sqrt(np.mean(np.sum(v * v, axis=1)))
            eng.v[:] = v[eng.order]
    mu0 = STATES[state] if state != "D" else mu
    law0 = final_law.with_friction(mu0)
    if minimising:
        fast_compression(run, "fast compression", p_start, law0)
        minimise_to_pressure(run, pressure, law0)
    else:
        compact(run, "compact", pressure, law0)
    equilibrate(run, "equilibrate", pressure, law0)
    if shared is not None and not shared.exists() and run.resume_phase <= run.phase:
        # the engine stands exactly at the end of the shared stage (not resumed past it)
        save_checkpoint(shared, {"meta": _assembly_meta(meta), **run.stage_dict()})
    if state == "C":
        mix(run, "mix", 1.005, pressure, rng_mix)
        compact(run, "recompact", pressure, final_law)
        equilibrate(run, "re-equilibrate", pressure, final_law)
    c = equilibrate(run, "final", pressure, final_law)
    cpu = _time.process_time() - t0
    pack = _final_packing(run, material.with_law(final_law), c, pressure, {
        "made_by": "quasistatic.md.prepare_state", "state": state, "mu0": mu0, "mu": mu, "seed": seed,
        "pressure_target": float(pressure), "n": n, "settings": s.to_dict(), "cpu_seconds_this_process": cpu,
        "cpu_seconds": run.cpu_seconds, **meta_extra, **_minimisation_meta(run, minimising),
    })
    if return_run:
        return pack, run
    return pack


def _minimisation_meta(run: Run, minimising: bool) -> dict:
    """What the metadata records of the assembly protocol (nothing for the compaction)."""
    if not minimising:
        return {}
    hist = run.results["minimisation"]["history"]
    return {"assembly_protocol": "minimisation",
            "minimisation": {k: [h[k] for h in hist] for k in ("phi", "p_ratio", "steps", "result")}}


def _assembly(path, state: str, meta: dict) -> Path | None:
    if path is None:
        return None
    if state not in ("A", "C"):
        raise InputError(f"assembly: only states A and C share a frictionless assembly, not {state}")
    return Path(path)


def _assembly_meta(meta: dict) -> dict:
    """What fixes the frictionless assembly: everything of the run but the recipe."""
    return {"stage": "frictionless assembly", **{k: v for k, v in meta.items() if k != "state"}}


def _final_packing(run: Run, material: Material, c: Check, target: float, meta: dict) -> Packing:
    eng = run.engine
    meta = dict(meta)
    meta.update({
        "steps": int(eng.step), "md_time": float(eng.time), "packing_fraction": c.phi, "coordination": c.z,
        "coordination_backbone": c.zstar, "rattler_fraction": c.rattler_fraction, "residuals": {
            "force": c.force_residual, "torque": c.torque_residual, "pressure": c.pressure / target - 1.0,
            "kinetic": float(c.kinetic)},
        "criteria": asdict(run.settings.criteria),
    })
    eng.v[:] = 0.0
    eng.w[:] = 0.0
    return eng.to_packing(material, meta)


def compress_isotropic(packing: Packing, pressures, *, settings: Settings | None = None, progress=True,
                       checkpoint=None, checkpoint_interval: float = 60.0, return_run: bool = False):
    """Equilibrated packings along an isotropic compression through ``pressures`` (Pa, in
    the order given), with the packing's material law (μ included) throughout.

    Returns a list of Packings, one per pressure.  Raises ConvergenceError (``.packing``
    the best state, ``.done`` the packings already finished) when a stage does not converge.
    """
    pressures = [float(p) for p in np.atleast_1d(pressures)]
    if not pressures or any(not (p > 0 and math.isfinite(p)) for p in pressures):
        raise InputError(f"pressures must be positive numbers, got {pressures}")
    s = Settings() if settings is None else settings
    law = packing.material.law
    meta = {"compress": pressures, "n": packing.n, "settings": s.to_dict(),
            "start_packing_fraction": packing.packing_fraction, "start_seed": packing.metadata.get("seed")}
    run = Run(None, s, progress=progress, checkpoint=checkpoint, checkpoint_interval=checkpoint_interval,
              final_frictionless=is_frictionless(law), meta=meta)
    if run.engine is None:
        run.engine = Engine.from_packing(packing, skin=s.skin * 2.0 * float(packing.radii.mean()))
    out = []
    with run.progress.bar(len(pressures), "compress", "pressure") as bar:
        for k, p in enumerate(pressures):
            bar.describe(f"compress to {p:.3g} Pa")
            out.append(_compressed(run, packing, pressures, k, law, out))
            bar.update()
    if return_run:
        return out, run
    return out


def _compressed(run: Run, packing: Packing, pressures: list, k: int, law: Law, done: list) -> Packing:
    """Stage k of :func:`compress_isotropic`: the packing equilibrated at ``pressures[k]``
    (``done``: the stages before, attached to a ConvergenceError)."""
    p = pressures[k]
    key = f"packing_{k}"
    compact(run, f"compress {p:.3g}", p, law)
    try:
        c = equilibrate(run, f"equil {p:.3g}", p, law)
    except ConvergenceError as err:
        err.done = done
        raise
    if key in run.results:  # finished before the checkpoint this run resumed from
        return run.results[key]
    meta_p = dict(packing.metadata)
    # CPU of the path so far (over processes); the preparation's stays under prepare_*
    meta_p = {**{n: v for n, v in meta_p.items() if not n.startswith("cpu_seconds")},
              **{f"prepare_{n}": v for n, v in meta_p.items() if n.startswith("cpu_seconds")}}
    meta_p.update({"made_by": "quasistatic.md.compress_isotropic", "pressure_target": p, "path": pressures,
                   "cpu_seconds": run.cpu_seconds})
    pk = _final_packing(run, packing.material, c, p, meta_p)
    run.results[key] = pk
    return pk
