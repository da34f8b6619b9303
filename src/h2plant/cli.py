"""Command line interface: ``h2plant <command> ...``.

Each command lives in the module that implements it; this file only dispatches, so that
``h2plant --help`` stays fast and does not import CasADi.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# command -> (module, one-line help). The module provides ``add_arguments(parser)`` and
# ``run(args) -> int``.
COMMANDS: dict[str, tuple[str, str]] = {
    "plot-valves": ("h2plant.hydraulics.plots", "draw valve-group and cylinder characteristics"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="h2plant",
        description="Kinetic H2 semi-active suspension plant model: build FMUs, run the "
        "paper's experiments, draw characteristics.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        mod = importlib.import_module(module)
        mod.add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    mod = importlib.import_module(args._module)
    try:
        return int(mod.run(args) or 0)
    except (ValueError, FileNotFoundError) as exc:  # model data and argument errors
        print(f"h2plant {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
