"""The sweep file (``hapto-sim sweep SWEEP.toml``): what a robustness campaign varies.

The smallest sweep file names tasks and seeds::

    [sweep]
    tasks = ["tasks/c_pull_upper_pin.toml", "tasks/b_insert_upper_pin.toml"]
    seeds = [0, 1, 2]

Every other key is optional (defaults in brackets; ``docs/sweeps.md`` has the whole reference):

``[sweep]``
    ``tasks`` task files or folders of them, relative to the current directory or else to the
    sweep file's folder; ``seeds`` a list of seeds or a count N (seeds 0 … N−1);
    ``operators`` operator presets [``["script"]``: each task's own scripted operator];
    ``fixtures`` ``[true]``, ``[false]`` or ``[true, false]`` [``[true]``];
    ``sampling`` ``"grid"``, ``"lhs"`` or ``"sobol"`` [``"grid"``]; ``samples`` parameter
    samples for lhs/sobol [16]; ``sample_seed`` [0]; ``keep_logs`` ``"failed"``, ``"all"`` or
    ``"none"`` [``"failed"``]; ``links`` link conditions, each ``{delay, jitter, loss, burst}``
    [no link] (the run's link model is seeded with the run's seed).
``[operators.NAME]``
    a custom operator preset: ``tremor_amplitude`` [m RMS, master], ``tremor_frequency`` [Hz]
    (a number or ``[lo, hi]``), ``drift_amplitude`` [m RMS, master], ``drift_time_constant`` [s],
    ``speed`` [-] (1 = the script's own pace), ``reaction_time`` [s]; ``base`` names a preset
    whose values it starts from.
``[parameters.NAME]``
    one uncertain parameter: ``target`` (default NAME; see :data:`TARGETS`), ``distribution``
    ``"uniform"`` (``low``, ``high``), ``"normal"`` (``mean``, ``std``) or ``"lognormal"``
    (``median``, ``sigma`` of the logarithm); grid sampling takes ``levels = [...]`` or
    ``grid_points`` quantiles of the distribution [3].

The targets are :data:`hapto_sim.session.variation.TARGETS`.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from hapto_sim.exceptions import InvalidInput
from hapto_sim.session.variation import TARGETS
from hapto_sim.tasks.operator_models import PRESETS, OperatorModel

#: Limits of the sweep's size: expansions beyond this are refused before anything runs.
MAX_RUNS = 1_000_000
MAX_FILE_BYTES = 1_000_000


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class LinkCondition(_Model):
    """One network condition between master and slave (the ``links`` list)."""

    delay: Annotated[float, Field(ge=0.0, le=10.0)] = 0.0
    """One-way delay [s]."""
    jitter: Annotated[float, Field(ge=0.0, le=10.0)] = 0.0
    """Delay jitter, standard deviation [s]."""
    loss: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.0
    """Mean packet loss [-]."""
    burst: Annotated[float, Field(ge=1.0, le=1e4)] = 1.0
    """Mean loss burst length [packets]."""

    @model_validator(mode="after")
    def _possible(self) -> LinkCondition:
        if self.loss > self.burst / (1.0 + self.burst):  # Gilbert–Elliott: P(good → bad) ≤ 1
            raise ValueError(
                f"loss {self.loss:g} with mean burst {self.burst:g} packets is impossible "
                f"(needs loss <= burst/(1 + burst) = {self.burst / (1.0 + self.burst):.3g})"
            )
        return self

    def params(self, seed: int) -> Any:
        """The run's :class:`~hapto_sim.teleop.link.LinkParams`, seeded with the run's seed."""
        from hapto_sim.teleop.link import LinkParams

        return LinkParams(
            delay=self.delay, jitter=self.jitter, loss=self.loss, burst=self.burst, seed=seed
        )

    def label(self) -> str:
        return (
            f"delay={self.delay:g},jitter={self.jitter:g},loss={self.loss:g},burst={self.burst:g}"
        )


class ParameterSpec(_Model):
    """One uncertain parameter."""

    name: str
    target: str
    distribution: Literal["uniform", "normal", "lognormal", "levels"] = "uniform"
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: Annotated[float, Field(gt=0.0)] | None = None
    median: Annotated[float, Field(gt=0.0)] | None = None
    sigma: Annotated[float, Field(gt=0.0)] | None = None
    levels: tuple[float, ...] | None = None
    grid_points: Annotated[int, Field(ge=1, le=101)] = 3

    @field_validator("target")
    @classmethod
    def _known_target(cls, v: str) -> str:
        if v not in TARGETS:
            close = [t for t in TARGETS if t.split(".")[-1] == v.split(".")[-1]]
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ValueError(f"unknown target {v!r}{hint} (known: {', '.join(TARGETS)})")
        return v

    @model_validator(mode="after")
    def _complete(self) -> ParameterSpec:
        need = {
            "uniform": ("low", "high"),
            "normal": ("mean", "std"),
            "lognormal": ("median", "sigma"),
            "levels": ("levels",),
        }[self.distribution]
        missing = [k for k in need if getattr(self, k) is None]
        if missing:
            raise ValueError(f"a {self.distribution} distribution needs {', '.join(missing)}")
        values = [getattr(self, k) for k in ("low", "high", "mean", "median")]
        values += list(self.levels or ())
        if any(v is not None and not math.isfinite(v) for v in values):
            raise ValueError("values must be finite")
        if self.distribution == "uniform" and not self.low < self.high:  # type: ignore[operator]
            raise ValueError(f"expected low < high, got {self.low} and {self.high}")
        if self.levels is not None and not self.levels:
            raise ValueError("levels must not be empty")
        return self

    def quantile(self, u: float) -> float:
        """The parameter's value at probability ``u`` in (0, 1) (inverse CDF)."""
        if self.distribution == "levels":
            assert self.levels is not None
            return self.levels[min(int(u * len(self.levels)), len(self.levels) - 1)]
        if self.distribution == "uniform":
            assert self.low is not None and self.high is not None
            return self.low + u * (self.high - self.low)
        from scipy.stats import norm

        z = float(norm.ppf(min(max(u, 1e-12), 1.0 - 1e-12)))
        if self.distribution == "normal":
            assert self.mean is not None and self.std is not None
            return self.mean + self.std * z
        assert self.median is not None and self.sigma is not None
        return self.median * math.exp(self.sigma * z)

    def grid(self) -> tuple[float, ...]:
        """The values a grid sweep takes: ``levels``, or ``grid_points`` mid-quantiles."""
        if self.levels is not None:
            return self.levels
        n = self.grid_points
        return tuple(self.quantile((i + 0.5) / n) for i in range(n))


class SweepSpec(_Model):
    """A validated sweep file."""

    path: Path
    tasks: tuple[Path, ...]
    seeds: tuple[int, ...]
    operators: tuple[str, ...] = ("script",)
    operator_models: Mapping[str, OperatorModel | None] = Field(default_factory=dict)
    fixtures: tuple[bool, ...] = (True,)
    sampling: Literal["grid", "lhs", "sobol"] = "grid"
    samples: Annotated[int, Field(ge=1, le=100_000)] = 16
    sample_seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    keep_logs: Literal["failed", "all", "none"] = "failed"
    links: tuple[LinkCondition | None, ...] = (None,)
    parameters: tuple[ParameterSpec, ...] = ()


class _SweepTable(_Model):
    tasks: Annotated[list[str], Field(min_length=1)]
    seeds: list[Annotated[int, Field(ge=0, lt=2**63)]] | Annotated[int, Field(ge=1, le=100_000)]
    operators: Annotated[list[str], Field(min_length=1)] = ["script"]
    fixtures: Annotated[list[bool], Field(min_length=1, max_length=2)] = [True]
    sampling: Literal["grid", "lhs", "sobol"] = "grid"
    samples: Annotated[int, Field(ge=1, le=100_000)] = 16
    sample_seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    keep_logs: Literal["failed", "all", "none"] = "failed"
    links: list[LinkCondition] | None = None


class _File(_Model):
    sweep: _SweepTable
    operators: dict[str, dict[str, Any]] = {}
    parameters: dict[str, dict[str, Any]] = {}


def _error(path: Path, exc: ValidationError, table: str = "") -> InvalidInput:
    """One line naming the file, the key (under ``table``) and what was expected."""
    err = exc.errors()[0]
    keys = [str(p) for p in err["loc"] if not str(p).startswith("function-")]
    where = ".".join([table, *keys] if table else keys)
    msg = err["msg"].removeprefix("Value error, ")
    return InvalidInput(f"{path}: {where}: {msg}" if where else f"{path}: {msg}")


def _resolve_tasks(path: Path, entries: Sequence[str]) -> tuple[Path, ...]:
    out: list[Path] = []
    for entry in entries:
        candidates = [Path(entry), path.parent / entry]
        found = next((c for c in candidates if c.exists()), None)
        if found is None:
            raise InvalidInput(
                f"{path}: sweep.tasks: no such task file or folder {entry!r} "
                f"(looked in the current directory and in {path.parent})"
            )
        if found.is_dir():
            files = sorted(found.glob("*.toml"))
            if not files:
                raise InvalidInput(f"{path}: sweep.tasks: no *.toml task files in {found}")
            out.extend(files)
        elif found.is_file():
            out.append(found)
        else:
            raise InvalidInput(f"{path}: sweep.tasks: {found} is not a regular file")
    return tuple(dict.fromkeys(p.resolve() for p in out))


def _operator_models(
    path: Path, names: Sequence[str], custom: Mapping[str, Mapping[str, Any]]
) -> dict[str, OperatorModel | None]:
    """The presets plus the file's own ``[operators.NAME]`` tables (validated by
    :class:`OperatorModel` itself, on top of their ``base``)."""
    models: dict[str, OperatorModel | None] = {"script": None, **PRESETS}
    for name, table in custom.items():
        if name == "script":
            raise InvalidInput(f"{path}: operators.script: the name 'script' is reserved")
        values = dict(table)
        base_name = values.pop("base", "average")
        base = models.get(base_name) if isinstance(base_name, str) else None
        if base is None:
            raise InvalidInput(
                f"{path}: operators.{name}.base: unknown preset {base_name!r} "
                f"(presets: {', '.join(PRESETS)})"
            )
        f = values.get("tremor_frequency")
        if isinstance(f, int | float) and not isinstance(f, bool):
            values["tremor_frequency"] = (f, f)
        try:
            models[name] = OperatorModel.model_validate({**base.model_dump(), **values})
        except ValidationError as exc:
            raise _error(path, exc, f"operators.{name}") from None
    for name in names:
        if name not in models:
            raise InvalidInput(
                f"{path}: sweep.operators: unknown operator {name!r} "
                f"(presets: {', '.join(models)}; or define [operators.{name}])"
            )
    return {n: models[n] for n in names}


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file.

    Raises:
        InvalidInput: One line naming the file, the key and what was expected.
    """
    path = Path(path)
    if not path.is_file():
        what = "no such sweep file" if not path.exists() else "not a regular file"
        raise InvalidInput(f"{path}: {what}")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise InvalidInput(f"{path}: larger than {MAX_FILE_BYTES} bytes; not a sweep file")
    try:
        raw = tomllib.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise InvalidInput(f"{path}: not UTF-8 text") from None
    except (tomllib.TOMLDecodeError, RecursionError, ValueError) as exc:
        raise InvalidInput(f"{path}: invalid TOML: {exc}") from None
    try:
        f = _File.model_validate(raw)
    except ValidationError as exc:
        raise _error(path, exc) from None
    s = f.sweep
    params: list[ParameterSpec] = []
    for name, table in f.parameters.items():
        data = {"target": name, **table, "name": name}
        if "levels" in table and "distribution" not in table:
            data["distribution"] = "levels"
        try:
            params.append(ParameterSpec.model_validate(data))
        except ValidationError as exc:
            raise _error(path, exc, f"parameters.{name}") from None
    seeds = tuple(range(s.seeds)) if isinstance(s.seeds, int) else tuple(s.seeds)
    if not seeds:
        raise InvalidInput(f"{path}: sweep.seeds: expected at least one seed")
    if len(set(seeds)) != len(seeds):
        raise InvalidInput(f"{path}: sweep.seeds: repeated seeds")
    spec = SweepSpec(
        path=path.resolve(),
        tasks=_resolve_tasks(path, s.tasks),
        seeds=seeds,
        operators=tuple(dict.fromkeys(s.operators)),
        operator_models=_operator_models(path, s.operators, f.operators),
        fixtures=tuple(dict.fromkeys(s.fixtures)),
        sampling=s.sampling,
        samples=s.samples,
        sample_seed=s.sample_seed,
        keep_logs=s.keep_logs,
        links=tuple(s.links) if s.links else (None,),
        parameters=tuple(params),
    )
    if s.sampling != "grid" and not params:
        raise InvalidInput(f"{path}: sweep.sampling: {s.sampling!r} needs [parameters.*] tables")
    return spec
