"""`swarm`: the operator CLI. Each subcommand group lives in its own module with a `register()`.

A module's register(subparsers) adds its parsers and sets `func` to a callable taking the parsed
args and returning an exit code. A ConfigError (bad argument, bad file) ends the program with one
line naming the argument and its value, and exit status 2.
"""

from __future__ import annotations

import argparse
import os
import sys

from swarmd.cli import acl, certs, feed, ls, probe, record, router, science, sim, steer, trials, watch
from swarmd.errors import ConfigError, SwarmdError

# Subcommand modules, in the order they appear in --help.
COMMAND_MODULES = (sim, science, trials, ls, watch, record, steer, feed, probe, router, certs, acl)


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
    """Run one `swarm` command. Output cut short by its reader (`swarm ls | head`) ends quietly."""
    try:
        rc = _dispatch(argv)
        sys.stdout.flush()  # inside the try: a closed pipe surfaces here, not at interpreter exit
        return rc
    except BrokenPipeError:
        # The reader left. Point stdout at /dev/null so that the interpreter's last flush is
        # silent too, and exit like a program killed by SIGPIPE (128 + 13).
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141


def _dispatch(argv: list[str] | None) -> int:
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
