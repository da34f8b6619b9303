"""Command line interface: ``h2plant <command> ...``.

Each command lives in the module that implements it; this file only dispatches, so that
``h2plant --help`` stays fast and does not import CasADi.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# command -> (module, one-line help[, add-arguments function, run function]). By default the
# module provides ``add_arguments(parser)`` and ``run(args) -> int``; command modules keep heavy
# imports (CasADi, matplotlib) inside their functions so that ``h2plant --help`` stays fast.
COMMANDS: dict[str, tuple[str, str]] = {
    "plot-valves": ("h2plant.hydraulics.plots", "draw valve-group and cylinder characteristics"),
    "kinematics": (
        "h2plant.vehicle.kinematics_report",
        "plot five-link suspension kinematics against wheel travel",
    ),
    "build-fmu": ("h2plant.fmu.cli", "build the FMI 2.0 FMUs (Co-Simulation + Model Exchange)"),
    "scenario": ("h2plant.scenarios.cli", "run one of the paper's experiments through the FMUs"),
    "paper": ("h2plant.scenarios.cli", "build the FMUs and run all the paper's experiments",
              "add_paper_arguments", "run_paper"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="h2plant",
        description="Kinetic H2 semi-active suspension plant model: build FMUs, run the "
        "paper's experiments, draw characteristics.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text, *fns) in COMMANDS.items():
        add_fn, run_fn = fns or ("add_arguments", "run")
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module, _run=run_fn)
        mod = importlib.import_module(module)
        getattr(mod, add_fn)(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    mod = importlib.import_module(args._module)
    try:
        return int(getattr(mod, args._run)(args) or 0)
    except (ValueError, FileNotFoundError) as exc:  # model data and argument errors
        print(f"h2plant {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
