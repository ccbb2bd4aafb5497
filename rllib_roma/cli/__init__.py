"""The ``rllib`` command (installed by this package): ``rllib train`` and ``rllib evaluate``.

Why: Ray 2.42 dropped RLlib's own CLI (``rllib = ray.rllib.scripts:cli``, last shipped in
2.40, where YAML files were forced onto the old API stack). This one keeps its forms —
``rllib train -f FILE.yaml``, ``rllib train file FILE.(yaml|py)``, ``rllib train --algo X
--env Y --config '{json}' --stop '{json}'`` — on the new API stack, for RoMA, the baselines
and every registered RLlib algorithm. Bad input is one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys

from rllib_roma.cli.errors import CLIError


class _Parser(argparse.ArgumentParser):
    """argparse, except that a usage error is one `CLIError` line (argparse prints the
    usage block first)."""

    def error(self, message):
        sub = self.prog.removeprefix("rllib").strip()
        raise CLIError(f"{sub}: {message}" if sub else message)


def build_parser() -> argparse.ArgumentParser:
    from rllib_roma.cli import evaluate, train

    parser = _Parser(prog="rllib", description="Train and evaluate RLlib algorithms (new API "
                     "stack): RoMA, MATD3Attention, MAAC and every registered RLlib algorithm.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser,
                                metavar="{train,evaluate}")
    train.add_parser(sub)
    evaluate.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        import rllib_roma  # noqa: F401  (registers our envs and algorithms)

        return args.handler(args)
    except CLIError as e:
        print(f"rllib: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rllib: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
