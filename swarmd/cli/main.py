"""`swarm`: the operator CLI. Each subcommand group lives in its own module with a `register()`.

A module's register(subparsers) adds its parsers and sets `func` to a callable taking the parsed
args and returning an exit code. A ConfigError (bad argument, bad file) ends the program with one
line naming the argument and its value, and exit status 2.
"""

from __future__ import annotations

import argparse
import sys

from swarmd.cli import certs, feed, probe, router, science, sim, steer, trials
from swarmd.errors import ConfigError, SwarmdError

# Subcommand modules, in the order they appear in --help.
COMMAND_MODULES = (sim, science, trials, probe, router, certs, steer, feed)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one clear line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="swarm", description="Operate a swarmd robot swarm (simulated or real).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for module in COMMAND_MODULES:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except SwarmdError as exc:  # DriverFault included
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"swarm {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
