"""Pieces shared by the MD subcommands (prepare, compress, triaxial, check-tangent): run
options, the checkpoint next to the output, the starting state, the best state of a failed run."""

from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path

from ..errors import ConvergenceError


def seconds(text: str) -> float:
    """A duration >= 0 in seconds (argparse type: a bad value is an argparse error, exit 2)."""
    import argparse

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value >= 0:  # NaN too
        raise argparse.ArgumentTypeError(f"must be a number of seconds >= 0, got {text!r}")
    return value


#: Settings fields whose option is not named after them (else dt_fraction -> --dt-fraction).
OPTIONS = {"inertia": "--inertia-number"}


def md_settings(**options):
    """MD Settings with the fields given on the command line (``options``: field -> value,
    None for the default); a value out of range is refused under its option's name
    (:data:`OPTIONS`), not recorded as it is."""
    from ..md.protocol import Settings, check_setting

    given = {k: v for k, v in options.items() if v is not None}
    for name, value in given.items():
        check_setting(name, value, OPTIONS.get(name, "--" + name.replace("_", "-")))
    return Settings(**given)


class _Default(float):
    """A default told apart from the same value given on the command line (by identity:
    argparse stores a non-string default as it is)."""


#: --checkpoint-interval when not given
CHECKPOINT_INTERVAL = _Default(60.0)


def add_run_arguments(parser) -> None:
    """--checkpoint, --checkpoint-interval, --quiet, --md-progress, -o/--output: how every MD command runs."""
    from ._common import add_output_option

    parser.add_argument("--checkpoint", default=None, help="checkpoint file (default OUTPUT.ckpt); resumed if present")
    parser.add_argument("--checkpoint-interval", type=seconds, default=CHECKPOINT_INTERVAL,
                        help="seconds between checkpoints")
    parser.add_argument("--quiet", action="store_true", help="no progress display")
    parser.add_argument("--md-progress", action="store_true",
                        help="the periodic MD status lines on a terminal too (else its progress bar only)")
    add_output_option(parser, required=True, help="output HDF5 file")


ENGINES = ("quasistatic", "lammps")


def add_engine_arguments(parser) -> None:
    """--engine, --ranks, --lmp: which MD engine runs the protocol (prepare, compress)."""
    parser.add_argument("--engine", choices=ENGINES, default="quasistatic",
                        help="MD engine: quasistatic (this toolkit's, default) or lammps (the same recipe written as "
                             "a LAMMPS input and run with mpirun; docs/md.md)")
    parser.add_argument("--ranks", type=int, default=None, metavar="K",
                        help="MPI processes of the LAMMPS run (--engine lammps only; default 1)")
    parser.add_argument("--lmp", default=None, metavar="EXECUTABLE",
                        help="LAMMPS executable (--engine lammps only; default lmp on PATH)")


def lammps_options(args, refused: dict) -> dict | None:
    """The LAMMPS engine's options of the command line (ranks, lmp), or None with --engine
    quasistatic.  --ranks and --lmp without --engine lammps, a --ranks below 1, and the
    options of ``refused`` (flag -> (given?, why)) that the LAMMPS recipe cannot honour are
    refused (InputError naming the flag) rather than ignored."""
    from ..errors import InputError

    if args.engine != "lammps":
        for flag, value in (("--ranks", args.ranks), ("--lmp", args.lmp)):
            if value is not None:
                raise InputError(f"{flag} is an option of --engine lammps (the engine is {args.engine})")
        return None
    if args.ranks is not None and args.ranks < 1:
        raise InputError(f"--ranks must be an integer >= 1, got {args.ranks}")
    for flag, (given, why) in refused.items():
        if given:
            raise InputError(f"{flag} cannot be used with --engine lammps: {why}")
    return {"ranks": 1 if args.ranks is None else args.ranks, "lmp": args.lmp}


def lammps_refusals(args) -> dict:
    """The run options of every MD command that the LAMMPS engine cannot honour."""
    return {"--checkpoint": (args.checkpoint is not None,
                             "a LAMMPS run is not checkpointed (it runs to the end or fails, leaving nothing)"),
            "--checkpoint-interval": (args.checkpoint_interval is not CHECKPOINT_INTERVAL,
                                      "a LAMMPS run is not checkpointed")}


def md_progress(args):
    """The progress display of an MD command: nothing with --quiet; the bar on a terminal
    and the periodic status lines otherwise, or with --md-progress both (md.Progress)."""
    from ..md.protocol import Progress

    return Progress(not args.quiet, lines=True if getattr(args, "md_progress", False) else None)


def add_inertia_number(parser, help: str, default=None, former=("--inertia",)) -> None:
    """``--inertia-number I``: a rate as an inertia number (``former``: its former spellings)."""
    from ._common import add_option

    add_option(parser, "--inertia-number", former=former, dest="inertia_number", type=float, default=default,
               metavar="I", help=help)


def checkpoint_path(args, *, announce: bool = True) -> Path:
    """--checkpoint, or OUTPUT.ckpt next to the output; with ``announce``, say on stderr
    (unless --quiet) that an existing one will be resumed."""
    out = Path(args.output)
    ckpt = Path(args.checkpoint) if args.checkpoint else out.with_name(out.name + ".ckpt")
    if announce and ckpt.exists() and not args.quiet:
        print(f"resuming from checkpoint {ckpt}", file=sys.stderr)
    return ckpt


def unconverged_path(out: Path) -> Path:
    """Where a failed run writing ``out`` saves its best state: OUTPUT-stem.unconverged.h5."""
    return out.with_name(out.stem + ".unconverged.h5")


def locked_outputs(run):
    """``run`` of an MD command (prepare, compress, triaxial), with its outputs (-o, the
    checkpoint, the unconverged state) refused if they would destroy its input FILE or a
    file of another kind (io.guard_outputs), and locked for the whole run (io.output_lock):
    a second run on the same output or checkpoint fails at once, naming the process."""
    import functools

    @functools.wraps(run)
    def locked(args):
        from .. import io
        from ._common import input_files

        out = Path(args.output)
        ckpt = checkpoint_path(args, announce=False)
        io.guard_outputs({"-o/--output": (out, "hdf5"), "--checkpoint": (ckpt, "checkpoint"),
                          "(unconverged state of -o)": (unconverged_path(out), "hdf5")},
                         inputs=input_files(args) if hasattr(args, "file") else [])
        with io.output_lock(out, ckpt):
            return run(args)

    return locked


def read_start(args):
    """The starting packing of an MD command (FILE and the reader options); a note on stderr
    when it carries no contact forces (the tangential springs then start at zero)."""
    from ._common import read_packing

    pack = read_packing(args)
    if pack.contact_forces is None:
        print(f"{args.file}: no contact forces stored; starting from the geometry (springs at zero)", file=sys.stderr)
    return pack


@contextmanager
def best_state_saved(out: Path):
    """Around an MD run writing ``out``: a ConvergenceError carrying the best state seen
    (``err.packing``) saves it, with its log, to OUTPUT-stem.unconverged.h5 and is raised
    again naming that file; one without a state passes through unchanged."""
    try:
        yield
    except ConvergenceError as err:
        best = getattr(err, "packing", None)
        if best is None:
            raise
        from .. import io

        bad = unconverged_path(out)
        io.save(bad, best, log=getattr(err, "log", None), results={"convergence_error": {"message": str(err)}})
        raise ConvergenceError(f"{err} -> best state saved to {bad}") from None
