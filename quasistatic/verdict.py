"""One verdict on equilibrium, the same for every command (info, convert, moduli, stability,
network, texture): thresholds, words and numbers.

The residual judged is r = max(max |ΣF| / ⟨F_N⟩, max |ΣΓ| / (⟨F_N⟩ ⟨d⟩)) over the
non-rattler grains (:class:`~quasistatic.equilibrium.EquilibriumReport`):

- r ≤ ``tolerance`` (default :data:`EQUILIBRIUM_TOLERANCE`): "in equilibrium";
- r ≤ :data:`FAR_RESIDUAL`: "near equilibrium": the moduli hold to about r (relative);
- above, or no grain carrying a force: "far from equilibrium", and ``moduli`` refuses.

The mean residual shown beside it is YADE's ``unbalancedForce()`` (mean |ΣF| over all grains
/ mean |F_N n + F_T| over the contacts, all grains counted as YADE counts every dynamic body),
the mean that YADE and LAMMPS users compare; it is shown, not judged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Residual r at or below which a packing is in equilibrium.
EQUILIBRIUM_TOLERANCE = 1e-4
#: Residual r above which a packing is far from equilibrium (moduli refused).
FAR_RESIDUAL = 1e-2
#: A negative normal force from a file down to −TENSILE_TOLERANCE ⟨F_N⟩ is round-off of the
#: writer: reported, and taken as zero in the force distribution (network).
TENSILE_TOLERANCE = 1e-3

IN, NEAR, FAR = "in equilibrium", "near equilibrium", "far from equilibrium"


@dataclass(frozen=True)
class Verdict:
    """The verdict on an EquilibriumReport: ``level`` (IN, NEAR or FAR), ``words`` (the
    sentence every command prints), the residuals it rests on and its thresholds."""

    level: str
    words: str
    residual: float
    force_residual: float
    torque_residual: float
    unbalanced_force: float
    tolerance: float
    far_residual: float
    n_tensile: int
    min_normal_force: float

    @property
    def in_equilibrium(self) -> bool:
        """r at or below the tolerance (and some grain carries a force)."""
        return self.level == IN

    @property
    def far(self) -> bool:
        """Far from equilibrium: moduli refused (unless --allow-unbalanced)."""
        return self.level == FAR

    @property
    def criterion(self) -> str:
        """The thresholds, as every command prints them."""
        return f"in <= {self.tolerance:g} < near <= {self.far_residual:g} < far (max force/torque residual)"

    def lines(self) -> list[tuple[str, str]]:
        """(label, value) pairs: the verdict as every command's text output shows it."""
        return verdict_lines(self.to_dict())

    def text(self, indent: str = "  ", width: int = 27) -> str:
        """:meth:`lines` as aligned text lines."""
        return "\n".join(f"{indent}{k.ljust(width)}{v}" for k, v in self.lines())

    def to_dict(self) -> dict:
        """JSON-ready: the words, the level, the residuals and the criterion."""
        return {
            "verdict": self.words, "level": self.level, "in_equilibrium": self.in_equilibrium,
            "max_force_residual": self.force_residual, "max_torque_residual": self.torque_residual,
            "mean_force_residual": self.unbalanced_force, "mean_force_residual_definition":
                "YADE unbalancedForce: mean |net force| over all grains / mean |contact force|",
            "criterion": self.criterion, "tolerance": self.tolerance, "far_residual": self.far_residual,
            "n_tensile": self.n_tensile, "min_normal_force": self.min_normal_force,
        }


def verdict_lines(d: dict) -> list[tuple[str, str]]:
    """(label, value) pairs of a verdict's ``to_dict()`` (values at most 64 characters)."""
    rows = [
        ("equilibrium", d["verdict"]),
        ("max net force / <F_N>", _num(d["max_force_residual"])),
        ("mean net force / <|f_c|>", f"{_num(d['mean_force_residual'])} (YADE unbalancedForce)"),
        ("max net torque / (<F_N> d)", _num(d["max_torque_residual"])),
        ("criterion", d["criterion"]),
    ]
    if d["n_tensile"]:
        rows.append(("tensile contacts", f"{d['n_tensile']} with F_N < 0, min {d['min_normal_force']:.2g} N "
                                         "(zero in force statistics)"))
    return rows


def _num(x) -> str:
    """A residual in the text: "-" for one that JSON carried as null (no contact)."""
    return "-" if x is None or not math.isfinite(x) else f"{x:.3e}"


def verdict(report, tolerance: float = EQUILIBRIUM_TOLERANCE) -> Verdict:
    """The verdict on ``report`` (an EquilibriumReport), ``tolerance`` the residual of "in equilibrium"."""
    r = max(report.force_residual, report.torque_residual)
    solid = math.isfinite(r) and report.rattler_fraction < 1.0  # a gas has no residual but is no solid
    if not solid:
        level, words = FAR, f"{FAR}: no grain carries a force"
    elif r <= tolerance:
        level, words = IN, IN
    elif r <= FAR_RESIDUAL:
        level, words = NEAR, f"{NEAR}: moduli reliable to ~{r:.1e}"
    else:
        level, words = FAR, f"{FAR}: relax it first"
    return Verdict(level, words, r, report.force_residual, report.torque_residual, report.unbalanced_force,
                   float(tolerance), FAR_RESIDUAL, report.n_tensile, report.min_normal_force)
