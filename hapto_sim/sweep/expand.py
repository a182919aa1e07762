"""Expanding a sweep file into runs: a grid, or a seeded Latin-hypercube or Sobol sample.

Every run is the product of one task, one operator, with or without fixtures, one link
condition, one seed and one point in parameter space. With ``sampling = "grid"`` the parameter
points are the Cartesian product of every parameter's grid values; with ``"lhs"`` or
``"sobol"`` they are ``samples`` points of a seeded Latin hypercube or scrambled Sobol sequence
(:mod:`scipy.stats.qmc`) on the unit cube, mapped through each parameter's inverse CDF. The same
parameter points are used for every task, operator and seed, so that those compare like for like.

A run's :attr:`Run.run_id` is a hash of everything that defines it (including the task file's
bytes), so it is stable across machines and re-expansions, and changes when the task file does.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from hapto_sim.exceptions import InvalidInput
from hapto_sim.sweep.spec import MAX_RUNS, LinkCondition, SweepSpec


@dataclass(frozen=True)
class Run:
    """One run of a sweep: an ordinary task check with these inputs."""

    task_path: Path
    seed: int
    operator: str
    fixtures: bool
    link: LinkCondition | None
    parameters: Mapping[str, float] = field(default_factory=dict)
    """target → value (see :data:`~hapto_sim.sweep.spec.TARGETS`)."""
    sample: int = 0
    """Index of the parameter point."""
    run_id: str = ""

    def inputs(self) -> dict[str, object]:
        """The run's inputs as flat columns (for the results table)."""
        out: dict[str, object] = {
            "run_id": self.run_id,
            "task_file": str(self.task_path),
            "seed": self.seed,
            "operator": self.operator,
            "fixtures": self.fixtures,
            "sample": self.sample,
            "link_delay": None if self.link is None else self.link.delay,
            "link_jitter": None if self.link is None else self.link.jitter,
            "link_loss": None if self.link is None else self.link.loss,
            "link_burst": None if self.link is None else self.link.burst,
        }
        for k, v in self.parameters.items():
            out[f"param.{k}"] = v
        return out


def _file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _run_id(spec: SweepSpec, run: Run, digests: Mapping[Path, str]) -> str:
    op = spec.operator_models.get(run.operator)
    key = {
        "task": run.task_path.name,
        "task_sha": digests[run.task_path],
        "seed": run.seed,
        "operator": run.operator,
        "operator_model": None if op is None else op.model_dump(mode="json"),
        "fixtures": run.fixtures,
        "link": None if run.link is None else run.link.model_dump(mode="json"),
        "parameters": {k: repr(float(v)) for k, v in sorted(run.parameters.items())},
    }
    blob = json.dumps(key, sort_keys=True, allow_nan=False).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def parameter_points(spec: SweepSpec) -> list[dict[str, float]]:
    """The points in parameter space ({} once when nothing is swept)."""
    params = spec.parameters
    if not params:
        return [{}]
    if spec.sampling == "grid":
        grids = [p.grid() for p in params]
        n = math.prod(len(g) for g in grids)
        if n > MAX_RUNS:
            raise InvalidInput(f"{spec.path}: the parameter grid has {n} points (> {MAX_RUNS})")
        return [
            {p.target: float(v) for p, v in zip(params, values, strict=True)}
            for values in itertools.product(*grids)
        ]
    from scipy.stats import qmc

    d = len(params)
    if spec.sampling == "lhs":
        unit = qmc.LatinHypercube(d=d, seed=spec.sample_seed).random(spec.samples)
    else:
        unit = qmc.Sobol(d=d, scramble=True, seed=spec.sample_seed).random(spec.samples)
    return [
        {p.target: float(p.quantile(float(u))) for p, u in zip(params, row, strict=True)}
        for row in unit
    ]


def expand(spec: SweepSpec) -> list[Run]:
    """Every run of the sweep, in a stable order (task, operator, fixtures, link, point, seed).

    Raises:
        InvalidInput: The sweep has more than :data:`~hapto_sim.sweep.spec.MAX_RUNS` runs, or two
            parameters set the same target.
    """
    targets = [p.target for p in spec.parameters]
    if len(set(targets)) != len(targets):
        dup = next(t for t in targets if targets.count(t) > 1)
        raise InvalidInput(f"{spec.path}: parameters: two tables set the target {dup!r}")
    points = parameter_points(spec)
    n = (
        len(spec.tasks)
        * len(spec.operators)
        * len(spec.fixtures)
        * len(spec.links)
        * len(points)
        * len(spec.seeds)
    )
    if n > MAX_RUNS:
        raise InvalidInput(f"{spec.path}: the sweep expands to {n} runs (> {MAX_RUNS})")
    digests = {p: _file_digest(p) for p in spec.tasks}
    runs: list[Run] = []
    for task, op, fx, link, (i, point), seed in itertools.product(
        spec.tasks, spec.operators, spec.fixtures, spec.links, enumerate(points), spec.seeds
    ):
        run = Run(task, seed, op, fx, link, point, i)
        runs.append(Run(task, seed, op, fx, link, point, i, run_id=_run_id(spec, run, digests)))
    return runs


def by_task(runs: list[Run], batch_size: int) -> Iterator[list[Run]]:
    """Batches of at most ``batch_size`` runs, each of one task (one scene compile per batch)."""
    groups: dict[Path, list[Run]] = {}
    for r in runs:
        groups.setdefault(r.task_path, []).append(r)
    for group in groups.values():
        for i in range(0, len(group), batch_size):
            yield group[i : i + batch_size]
