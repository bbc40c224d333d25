"""Entry point of the ``swarmscan`` command.

Each sub-command lives in its own module under ``swarmscan.cli`` and exposes ``register(subparsers)``
which adds its parser and sets ``func``. Heavy imports happen inside the command functions, so
``swarmscan --help`` stays fast and a missing optional extra only affects the command that needs it.
"""

from __future__ import annotations

import importlib
import logging
import sys

from swarmscan.cli.common import OneLineErrorParser, setup_logging
from swarmscan.errors import SwarmScanError

log = logging.getLogger(__name__)

# Sub-command modules, in the order of the workflow. A module missing here is simply not offered.
COMMAND_MODULES = [
    "swarmscan.cli.params_cmd",
    "swarmscan.cli.plan_cmd",
    "swarmscan.cli.render_cmd",
    "swarmscan.cli.simulate_cmd",
    "swarmscan.cli.smooth_cmd",
    "swarmscan.cli.reconstruct_cmd",
    "swarmscan.cli.evaluate_cmd",
    "swarmscan.cli.report_cmd",
    "swarmscan.cli.demo_cmd",
]


def build_parser() -> OneLineErrorParser:
    parser = OneLineErrorParser(prog="swarmscan", description="Multi-drone 3D building reconstruction.")
    parser.add_argument("-v", "--verbose", action="count", default=1, help="more log output (-vv: debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineErrorParser)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(0 if args.quiet else args.verbose)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except SwarmScanError as exc:
        sys.stderr.write(f"swarmscan {args.command}: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"swarmscan {args.command}: interrupted; outputs written so far are kept\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
