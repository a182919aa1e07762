"""Options shared by the subcommands, each range-checked at parse time, and progress output.

Every numeric option has a stated range (shown in ``--help`` and in docs/security.md); a value
outside it is refused by argparse with one line and exit code 2. Limits:

=================  =====================================  ==============================
option             range                                  why
=================  =====================================  ==============================
``--seed``         integer in [0, 2³² − 1]                numpy's seed range
``--duration``     (0, ``--max-duration``] s              bounded work
``--max-duration`` (0, 1e6] s, default :data:`MAX_DURATION` overridable cap
=================  =====================================  ==============================
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable

from hapto_sim.exceptions import InvalidInput
from hapto_sim.validation import check_int, check_number

#: Largest seed [-]: numpy's ``default_rng`` takes 0..2³²−1 per word; we keep one word.
MAX_SEED: int = 2**32 - 1

#: Default cap on a simulated duration [s] (one hour); ``--max-duration`` overrides it.
MAX_DURATION: float = 3600.0

#: Largest ``--max-duration`` [s] (about 11.6 days of simulated time).
MAX_DURATION_LIMIT: float = 1e6

#: Plot formats (matplotlib writes the format of the extension).
PLOT_SUFFIXES: tuple[str, ...] = (".png", ".pdf", ".svg")

#: Simulated time above which a run prints progress on stderr [s].
PROGRESS_AFTER: float = 30.0


def number(
    lo: float, hi: float, unit: str = "", *, lo_open: bool = False, hi_open: bool = False
) -> Callable[[str], float]:
    """An argparse ``type=`` for a finite float in a range (see :func:`check_number`)."""

    def parse(text: str) -> float:
        try:
            return check_number("value", text, lo, hi, unit, lo_open=lo_open, hi_open=hi_open)
        except InvalidInput as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix("value ")) from None

    parse.__name__ = "number"
    return parse


def integer(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse ``type=`` for an int in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            return check_int("value", text, lo, hi)
        except InvalidInput as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix("value ")) from None

    parse.__name__ = "integer"
    return parse


SEED = integer(0, MAX_SEED)
"""``--seed``: an integer in [0, 2³² − 1]."""


def add_seed(p: argparse.ArgumentParser, default: int | None, help: str) -> None:
    p.add_argument("--seed", type=SEED, default=default, help=f"{help}; 0..{MAX_SEED}")


LINK_HELP = (
    "master-slave link model: 'thesis' (0.5 ms ± 0.03 ms, 5 %% loss in bursts of 2) or "
    "delay=S,jitter=S,loss=FRACTION[,burst=PACKETS,dist=normal|uniform|exponential,fifo=0|1,"
    "seed=N] (times in s or with ms, e.g. delay=250ms,loss=0.05,burst=3; seed 0 unless given)"
)


def add_link(p: argparse.ArgumentParser) -> None:
    """``--link SPEC``: the master–slave link model (:func:`hapto_sim.teleop.link.parse_link`;
    parsed by :func:`parsed_link`, so a bad value is exit 2 with one line naming the key)."""
    p.add_argument("--link", default=None, metavar="SPEC", help=LINK_HELP)


def parsed_link(args: argparse.Namespace) -> object:
    """``args.link`` as :class:`~hapto_sim.teleop.link.LinkParams` (None without ``--link``).

    Raises:
        InvalidInput: an unknown key or a value out of its range, named.
    """
    if args.link is None:
        return None
    from hapto_sim.teleop.link import parse_link

    return parse_link(args.link)


def add_duration(p: argparse.ArgumentParser, default: float, help: str) -> None:
    """``--duration`` [s] and its cap ``--max-duration`` [s]."""
    p.add_argument(
        "--duration",
        type=number(0.0, MAX_DURATION_LIMIT, "s", lo_open=True),
        default=default,
        help=f"{help} [s] ({default:g}; at most --max-duration)",
    )
    p.add_argument(
        "--max-duration",
        type=number(0.0, MAX_DURATION_LIMIT, "s", lo_open=True),
        default=MAX_DURATION,
        metavar="S",
        help=f"cap on --duration [s] (default {MAX_DURATION:g}, at most {MAX_DURATION_LIMIT:g})",
    )


def checked_duration(args: argparse.Namespace) -> float:
    """``args.duration`` once it is within ``args.max_duration``."""
    if args.duration > args.max_duration:
        raise InvalidInput(
            f"--duration {args.duration:g} s is above the cap of {args.max_duration:g} s "
            "(raise it with --max-duration)"
        )
    return float(args.duration)


def progress_printer(label: str, enabled: bool = True) -> Callable[[float], None] | None:
    """A ``progress(fraction)`` callback for long runs: a rewritten line on a terminal, else
    a line per 10 % and at most one per 5 s of wall time; None when not ``enabled``."""
    if not enabled:
        return None
    tty = sys.stderr.isatty()
    state = {"next": 0.1, "last": time.monotonic()}

    def progress(fraction: float) -> None:
        if tty:
            print(f"\r{label} {100 * fraction:5.1f} %", end="", file=sys.stderr, flush=True)
            if fraction >= 1.0:
                print(file=sys.stderr)
            return
        now = time.monotonic()
        if fraction >= state["next"] and now - state["last"] >= 5.0 or fraction >= 1.0:
            print(f"{label} {100 * fraction:5.1f} %", file=sys.stderr, flush=True)
            state["next"] = fraction + 0.1
            state["last"] = now

    return progress


def add_bilateral(p: argparse.ArgumentParser) -> None:
    """``--bilateral`` / ``--no-bilateral`` into ``args.bilateral`` (None: as each task file's
    ``[bilateral]`` table says)."""
    p.add_argument(
        "--bilateral",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the arm's bilateral mode: the operator feels the environment force estimated from "
        "the chamber pressures, scaled, through an energy-bounding passivity controller "
        "(default: as each task file's [bilateral] table says)",
    )
