"""Gains of the thesis' three Lyapunov bilateral controllers (Chapter 5), with thesis defaults.

- :class:`ForceModeGains`: force mode, constrained motion, laws (5.1)/(5.2), Section 5.2.3.1.
- :class:`FreeMotionGains`: displacement mode, free motion, laws (5.42)/(5.43), Section 5.3.3.1.
- :class:`CombinedGains`: displacement mode, free and constrained motion, laws (5.100)/(5.101),
  Section 5.4.3.1.

The defaults are the printed thesis values. They are positive and finite, which is all that is
validated here; whether they satisfy the thesis' stability conditions is a separate question
answered by :mod:`hapto_sim.control.stability` (they do not all do so).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields, replace
from typing import TypeVar

from hapto_sim.exceptions import InvalidInput, InvalidParameter

G = TypeVar("G", "ForceModeGains", "FreeMotionGains", "CombinedGains")


def _validate_positive_finite(obj: object) -> None:
    """Raise InvalidParameter unless every dataclass field of ``obj`` is a finite number > 0."""
    name = type(obj).__name__
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise InvalidParameter(f"{name}.{f.name} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise InvalidParameter(f"{name}.{f.name} must be finite, got {value!r}")
        if value <= 0.0:
            raise InvalidParameter(f"{name}.{f.name} must be > 0, got {value!r}")


@dataclass(frozen=True)
class ForceModeGains:
    """Gains of the force-mode controller (5.1)/(5.2); defaults from Section 5.2.3.1."""

    k_p: float = 9.2e-11
    """k_p, pressure-error gain of (5.1) [V/Pa^1.5]."""
    K_ps: float = 1.0
    """K_ps, position scaling slave/master of (5.3) [-]."""
    alpha: float = 2.0
    """α, operator-force scaling of (5.1) [-]; the thesis sets it from (5.38)."""
    K_fs: float = 1.0 / 12500.0
    """K_fs = |F_m^max / F_l^max|, force scaling (5.39) [-]; enters only through (5.38)."""

    def __post_init__(self) -> None:
        _validate_positive_finite(self)


@dataclass(frozen=True)
class FreeMotionGains:
    """Gains of the free-motion displacement controller (5.42)/(5.43); Section 5.3.3.1."""

    K_p1: float = 0.125
    """K_p1, position-error gain of (5.42) [V/(m·Pa^0.5)]."""
    K_p2: float = 4.0e-11
    """K_p2, load-pressure gain of (5.42) [V/Pa^1.5]."""
    K_p3: float = 50.0
    """K_p3, virtual-spring gain of (5.43) [N/m]."""
    K_p4: float = 1.5798e-8
    """K_p4, load-pressure gain of (5.43) [N/Pa = m²]; (5.97) requires K_p3·C/A."""

    def __post_init__(self) -> None:
        _validate_positive_finite(self)


@dataclass(frozen=True)
class CombinedGains:
    """Gains of the combined free/constrained displacement controller (5.100)/(5.101).

    Defaults from Section 5.4.3.1.
    """

    K_p1: float = 0.05
    """K_p1, position-error gain of (5.100) [V/(m·Pa^0.5)]."""
    K_p2: float = 2.1e-11
    """K_p2, load-pressure gain of (5.100) [V/Pa^1.5]."""
    K_p3: float = 60.0
    """K_p3, virtual-spring gain of (5.101) [N/m]."""
    K_p4: float = 1.8957e-8
    """K_p4, load-pressure gain of (5.101) [N/Pa = m²]; (5.138) requires K_p3·C/A."""

    def __post_init__(self) -> None:
        _validate_positive_finite(self)


GAINS_BY_MODE: dict[str, type[ForceModeGains] | type[FreeMotionGains] | type[CombinedGains]] = {
    "force": ForceModeGains,
    "free": FreeMotionGains,
    "combined": CombinedGains,
}
"""Gain class of each controller, keyed by the controller's ``name``."""


def _parse_overrides(overrides: Mapping[str, object] | Iterable[str]) -> dict[str, object]:
    """Turn ``{"K_p1": "0.1"}`` or ``["K_p1=0.1", ...]`` into a dict of raw values."""
    if isinstance(overrides, Mapping):
        return dict(overrides)
    if isinstance(overrides, str):
        overrides = [overrides]
    out: dict[str, object] = {}
    for item in overrides:
        if not isinstance(item, str) or "=" not in item:
            raise InvalidInput(f"gain override must look like NAME=VALUE, got {item!r}")
        key, _, raw = item.partition("=")
        key = key.strip()
        if not key:
            raise InvalidInput(f"gain override has an empty NAME: {item!r}")
        out[key] = raw.strip()
    return out


def gains_with_overrides(base: G, overrides: Mapping[str, object] | Iterable[str]) -> G:
    """Return a copy of ``base`` with some gains replaced.

    Args:
        base: The gains to start from (e.g. ``FreeMotionGains()``, the thesis defaults).
        overrides: Either a mapping ``{"K_p3": 40.0}`` / ``{"K_p3": "40"}`` or an iterable of
            ``"NAME=VALUE"`` strings (as given on a command line). Names are the dataclass field
            names (``k_p``, ``K_ps``, ``alpha``, ``K_fs``, ``K_p1`` … ``K_p4``), case-sensitive.

    Returns:
        A new, validated gains object of the same type.

    Raises:
        InvalidInput: Unknown name, malformed item, or a value that does not parse as a float.
        InvalidParameter: The resulting gains are not all positive and finite.
    """
    cls = type(base)
    valid = [f.name for f in fields(cls)]
    changes: dict[str, float] = {}
    for key, raw in _parse_overrides(overrides).items():
        if key not in valid:
            raise InvalidInput(
                f"unknown gain {key!r} for {cls.__name__}; valid names: {', '.join(valid)}"
            )
        if isinstance(raw, bool):
            raise InvalidInput(f"gain {key}: expected a number, got {raw!r}")
        try:
            value = float(raw)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise InvalidInput(f"gain {key}: cannot parse {raw!r} as a number") from None
        changes[key] = value
    return replace(base, **changes)


def gains_from_overrides(mode: str, overrides: Mapping[str, object] | Iterable[str] = ()) -> object:
    """Thesis default gains of controller ``mode`` with ``NAME=VALUE`` overrides applied.

    Args:
        mode: ``"force"``, ``"free"`` or ``"combined"``.
        overrides: See :func:`gains_with_overrides`.

    Returns:
        A :class:`ForceModeGains`, :class:`FreeMotionGains` or :class:`CombinedGains`.

    Raises:
        InvalidInput: Unknown mode, unknown gain name or unparsable value.
        InvalidParameter: A resulting gain is not positive and finite.
    """
    try:
        cls = GAINS_BY_MODE[mode]
    except KeyError:
        raise InvalidInput(
            f"unknown controller {mode!r}; expected one of {', '.join(GAINS_BY_MODE)}"
        ) from None
    return gains_with_overrides(cls(), overrides)


def matched_pressure_gain(K_p3: float, piston_area: float, compliance: float) -> float:
    """K_p4 that satisfies (5.97)/(5.138) exactly: ``K_p4 = K_p3 C / A`` [m²].

    Args:
        K_p3: Virtual-spring gain [N/m].
        piston_area: A [m²].
        compliance: C [m⁵/N].
    """
    return K_p3 * compliance / piston_area


def alpha_from_force_scaling(K_ps: float, K_fs: float, k_s: float, k_h: float) -> float:
    """Force-scaling parameter (5.38): ``α = 1/K_ps + K_fs k_s / k_h`` [-].

    Args:
        K_ps: Position scaling [-].
        K_fs: Force scaling (5.39) [-].
        k_s: Environment stiffness [N/m].
        k_h: Operator-arm stiffness [N/m].
    """
    return 1.0 / K_ps + K_fs * k_s / k_h
