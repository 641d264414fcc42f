"""The ``gfc`` command (DESIGN.md §8).

Each subcommand lives next to the code it drives and registers itself through a
``register(subparsers)`` function; this file only lists them. A :class:`gfc.errors.GFCError`
(a user's mistake or an unusable result) is printed as one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from gfc.errors import GFCError
from gfc.version import __version__

# Modules that define ``register(subparsers)``. Listed in the order `gfc --help` shows them.
COMMAND_MODULES: tuple[str, ...] = (
    "gfc.compose.cli",      # sample, demo
    "gfc.diffusion.cli",    # train
    "gfc.sim.cli",          # render
    "gfc.data.cli",         # collect, build-library, skills, eval-skills
    "gfc.eval.cli",         # tasks, plan, eval
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gfc", description="Generative Factor Chaining planner")
    parser.add_argument("--version", action="version", version=f"gfc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a part of the package not built yet
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def set_threads() -> None:
    """One intra-op thread by default: GFC's tensors are small, and several threads per process
    on a shared 2-core machine spin against each other (measured: 0.7 s vs 60 s for the same
    sampling job). ``GFC_THREADS`` overrides."""
    import torch

    torch.set_num_threads(max(1, int(os.environ.get("GFC_THREADS", "1"))))


def main(argv: Sequence[str] | None = None) -> int:
    set_threads()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        rc = args.func(args)
    except GFCError as exc:
        print(f"gfc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gfc {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())


def _entry() -> None:
    sys.exit(main())
