"""The ``hapto-sim`` command line.

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds its parser
and sets ``func`` (a callable taking the parsed namespace and returning an exit code). Expected
failures raise :class:`hapto_sim.HaptoSimError`; :func:`main` turns them into one line on stderr
and exit code 2, never a traceback. A diverged simulation
(:class:`~hapto_sim.exceptions.SimulationDiverged`) is a failed run: one line and exit code 1.
Anything else (a bug) is also reported in one line, exit code 2; set ``HAPTO_SIM_DEBUG=1`` to
see its traceback.

Exit codes: 0 ok, 1 a check failed or the simulation diverged, 2 bad input.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from hapto_sim import __version__
from hapto_sim.exceptions import HaptoSimError, SimulationDiverged

#: Subcommand modules, in the order ``--help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "rig",
    "run",
    "check",
    "replay",
    "export",
    "serve",
    "slave",
    "sweep",
)

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse with exit code 2 and a one-line message on bad arguments (argparse's default)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="hapto-sim",
        description=(
            "Simulator for haptic teleoperation of hydraulic manipulators in live-line "
            "maintenance. Headless by default."
        ),
    )
    parser.add_argument("--version", action="version", version=f"hapto-sim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMAND_MODULES:
        module = importlib.import_module(f"hapto_sim.cli.{name}")
        module.register(sub)
    return parser


def _quiet_mujoco_warnings() -> None:
    """MuJoCo prints every instability warning to stderr (thousands of lines for one blow-up);
    the divergence guard reports it in one line instead (:mod:`hapto_sim.divergence`)."""
    import mujoco

    mujoco.set_mju_user_warning(lambda message: None)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 400 else text[:397] + "..."


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a bad argument (one line, exit 2)
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    debug = bool(os.environ.get("HAPTO_SIM_DEBUG"))
    if not debug:
        _quiet_mujoco_warnings()
    try:
        return int(args.func(args))
    except SimulationDiverged as exc:
        print(f"hapto-sim {args.command}: failed: {_one_line(exc)}", file=sys.stderr)
        return EXIT_CHECK_FAILED
    except HaptoSimError as exc:
        print(f"hapto-sim {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"hapto-sim {args.command}: interrupted", file=sys.stderr)
        return 130
    except (OSError, MemoryError, RecursionError) as exc:
        if debug:
            raise
        print(f"hapto-sim {args.command}: error: {type(exc).__name__}: {_one_line(exc)}",
              file=sys.stderr)  # fmt: skip
        return EXIT_BAD_INPUT
    except Exception as exc:
        if debug:
            raise
        print(
            f"hapto-sim {args.command}: internal error (a bug; HAPTO_SIM_DEBUG=1 shows the "
            f"traceback): {type(exc).__name__}: {_one_line(exc)}",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
