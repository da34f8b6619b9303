"""Command line interface: ``h2plant <command> ...``.

Each command lives in the module that implements it; this file only dispatches. Command modules
are imported lazily: ``h2plant --help`` imports none of them (no CasADi, no numpy), and
``h2plant <command> ...`` imports only that command's module.

Adding a command is one entry in :data:`COMMANDS`::

    "control": Command("h2plant.control.cli", "design and check controllers on the plant"),

where ``h2plant/control/cli.py`` defines ``add_arguments(parser)`` and ``run(args) -> int``
(other function names: ``Command(module, help, add="...", run="...")``). Keep heavy imports
inside ``run``. Argument types for checked numbers (:func:`positive_int`, :func:`finite_float`,
...) and :func:`check_output_dir` are here for every command to use.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import NamedTuple


class Command(NamedTuple):
    module: str  # implementing module, imported only when the command runs (or asks for help)
    help: str  # one line for ``h2plant --help``
    add: str = "add_arguments"  # module function adding the command's arguments to a parser
    run: str = "run"  # module function ``(args) -> exit code``


COMMANDS: dict[str, Command] = {
    "build-fmu": Command(
        "h2plant.fmu.cli", "build the FMI 2.0 FMUs (Co-Simulation + Model Exchange)"
    ),
    "paper": Command(
        "h2plant.scenarios.cli",
        "build the FMUs and run all the paper's experiments",
        add="add_paper_arguments",
        run="run_paper",
    ),
    "scenario": Command(
        "h2plant.scenarios.cli", "run one of the paper's experiments through the FMUs"
    ),
    "plot-valves": Command(
        "h2plant.hydraulics.plots", "draw valve-group and cylinder characteristics"
    ),
    "kinematics": Command(
        "h2plant.vehicle.kinematics_report",
        "plot five-link suspension kinematics against wheel travel",
    ),
    "control": Command(
        "h2plant.control.cli",
        "design the semi-active controllers and run them in closed loop on the FMUs",
    ),
    "sweep": Command("h2plant.sweep.cli", "parameter studies on the FMUs, local or on Dask"),
    "identify": Command(
        "h2plant.identify.cli", "fit FMU parameters to measured rig data, with uncertainties"
    ),
    "calibrate": Command("h2plant.calibrate.cli",
                         "calibrate the assumed data to the paper's figures and claims"),
}


class UserError(ValueError):
    """A user error: printed as one line ``h2plant <command>: error: ...``, exit code 2."""


# -- exit status: one rule for paper, scenario, control, sweep, identify ---------------------

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2

#: The exit-status rule, for the ``--help`` epilog of every command that runs the FMUs (README,
#: Commands, and docs/commands.md state the same).
EXIT_STATUS = (
    "exit status: 0 = the command did its job: every run completed and every output was "
    "written{results}; 1 = a run failed at run time (the other runs' results are kept, the "
    "failed one is recorded with its message){check}; 2 = usage error (bad option, file or "
    "value), refused before anything is built or run."
)


def exit_status_epilog(judged: str | None = "claim", check: bool = True) -> str:
    """The exit-status paragraph of a command's ``--help``.

    ``judged``: what the command judges ("claim", "target"; None: nothing), which is a result
    when it does not hold; ``check``: the command has ``--check``, with which a judged one
    that does not hold exits 1."""
    results = (f" ({judged}s that do not hold are results: \"no\" rows in the summary, "
               "listed on stderr)" if judged else "")
    tail = f", or --check was given and a judged {judged} does not hold" if check else ""
    return EXIT_STATUS.format(results=results, check=tail)


class RunError(RuntimeError):
    """A failure at run time after the input was accepted (a compile of the generated C that
    fails, worker processes that keep dying): one line, exit code 1. Any other exception is a
    bug and keeps its traceback."""


# -- argument types: argparse reports their errors as "argument --x: ..." with exit code 2 ----


def _number(text: str, kind=float):
    try:
        value = kind(text)
    except ValueError:
        what = "an integer" if kind is int else "a number"
        raise argparse.ArgumentTypeError(f"{text!r}: expected {what}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (``--jobs``, counts)."""
    value = _number(text, int)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= 1")
    return value


def int_at_least(minimum: int):
    """Argument type: an integer >= ``minimum``."""

    def parse(text: str) -> int:
        value = _number(text, int)
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= {minimum}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def int_in(lo: int, hi: int):
    """Argument type: an integer in ``[lo, hi]``."""

    def parse(text: str) -> int:
        value = _number(text, int)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer in [{lo}, {hi}]")
        return value

    parse.__name__ = f"integer in [{lo}, {hi}]"
    return parse


def finite_float(text: str) -> float:
    """A finite number (no nan, no inf)."""
    return _number(text, float)


def float_in(lo: float, hi: float, unit: str = "", *, open_lo: bool = False):
    """Argument type: a finite number in ``[lo, hi]`` (``(lo, hi]`` if ``open_lo``)."""

    def parse(text: str) -> float:
        value = _number(text, float)
        if (value <= lo if open_lo else value < lo) or value > hi:
            u = f" {unit}" if unit else ""
            raise argparse.ArgumentTypeError(
                f"{text!r}: expected a value in {'(' if open_lo else '['}{lo:g}, {hi:g}]{u}"
            )
        return value

    parse.__name__ = "number"
    return parse


# -- output folders ------------------------------------------------------------------------


def check_output_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """Refuse (:class:`UserError`) an output folder that cannot be written, before any work.

    ``path`` may exist (a writable folder) or not (its nearest existing parent must be a
    writable folder). Nothing is created.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"{option} {path}: is an existing file; expected a folder")
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise UserError(
            f"{option} {path}: {probe} is an existing file; expected a folder or a new path"
        )
    if not os.access(probe, os.W_OK | os.X_OK):
        raise UserError(f"{option} {path}: folder {probe} is not writable")
    return path


def make_output_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """Create the (checked) output folder; an OS refusal becomes a :class:`UserError`."""
    path = check_output_dir(path, option)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".h2plant_write_test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UserError(f"{option} {path}: cannot write there ({exc.strerror or exc})") from None
    return path


class new_output_dir:  # noqa: N801 - used as a context manager, like open()
    """``with new_output_dir(path): ...``: make the (checked) folder before the work, and
    remove it again if the work fails before writing anything into it (a refused run leaves
    no empty folder behind)."""

    def __init__(self, path: str | os.PathLike, option: str = "--out"):
        path = Path(path)
        missing = []
        p = path
        while not p.exists() and p.parent != p:
            missing.append(p)
            p = p.parent
        self.missing = missing  # created here, deepest first
        self.path = make_output_dir(path, option)

    def __enter__(self) -> Path:
        return self.path

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            for p in self.missing:
                try:
                    p.rmdir()  # only if still empty
                except OSError:
                    break
        return False


# -- parser and dispatch -------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """Usage errors in one line: ``h2plant <command>: error: ...`` and exit code 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _command_of(argv: list[str]) -> str | None:
    """The command named in ``argv`` (the first word that is not an option), if known."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only ``command``'s module is imported and gets its full arguments."""
    import importlib

    parser = _Parser(
        prog="h2plant",
        description="Kinetic H2 semi-active suspension plant model: build FMUs, run the "
        "paper's experiments, draw characteristics.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, cmd in COMMANDS.items():
        p = sub.add_parser(name, help=cmd.help, description=cmd.help)
        p.set_defaults(_command=cmd)
        if name == command:
            try:
                mod = importlib.import_module(cmd.module)
            except ImportError as exc:  # a registered command whose module is missing/broken
                parser.exit(2, f"h2plant {name}: error: the command is not available: {exc}\n")
            getattr(mod, cmd.add)(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    import importlib

    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    cmd: Command = args._command
    try:
        run = getattr(importlib.import_module(cmd.module), cmd.run)
        return int(run(args) or 0)
    except (ValueError, OSError) as exc:  # argument, model data, file system and FMU errors
        text = str(exc) if not isinstance(exc, OSError) or not exc.filename else (
            f"{exc.filename}: {exc.strerror or exc}"
        )
        print(f"h2plant {args.command}: error: {text}", file=sys.stderr)
        return EXIT_USAGE
    except RunError as exc:  # accepted input, failed work (a compile that stops, dead workers)
        print(f"h2plant {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f"h2plant {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
