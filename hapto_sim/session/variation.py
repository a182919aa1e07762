"""A run's uncertain parameters and operator model, applied to its task and its plant.

A :class:`Variation` is pure data (target → value, see :data:`TARGETS`) that a
:class:`~hapto_sim.session.Session` takes beside its seed, and records in the session log's
metadata (:meth:`Variation.as_meta`), so that a replay applies the same variation
(:meth:`Variation.from_meta`). Its appliers return modified copies and never touch shared state:

- :meth:`Variation.task`: the operator model on the ``[operator]`` script and the fixture
  spring scale factors (composite tasks: every step);
- :meth:`Variation.actuator_params`: the hydraulic and friction scale factors on every actuator's
  :class:`~hapto_sim.hydraulics.params.ActuatorParams`;
- :meth:`Variation.compile`: the scene compiled once per process and copied per run, with the
  payload scale factor on the moving live-line hardware (bodies outside the arm that have
  joints, and their subtrees; :meth:`Variation.model`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from hapto_sim.exceptions import InvalidInput
from hapto_sim.tasks.operator_models import OperatorModel, _replace, apply_operator

#: The parameters a variation can change: target → what it scales or sets [unit]. Targets under
#: ``hydraulics``, ``friction``, ``payload`` and ``fixture`` are scale factors on the nominal
#: value (1 = nominal); ``operator`` targets are absolute values that override the operator model.
TARGETS: dict[str, str] = {
    "hydraulics.bulk_modulus": "oil bulk modulus β (3.5) [×]",
    "hydraulics.valve_gain": "valve orifice area gradient w (3.2), i.e. the flow gain [×]",
    "hydraulics.spool_gain": "spool gain, spool travel per volt (3.4) [×]",
    "hydraulics.valve_time_constant": "spool time constant τ (3.4) [×]",
    "hydraulics.supply_pressure": "supply pressure P_s [×]",
    "friction.static": "static friction F_S (3.9) [×]",
    "friction.coulomb": "Coulomb friction F_C (3.9) [×]",
    "friction.all": "static and Coulomb friction together [×]",
    "payload.mass": "mass and inertia of the moving live-line hardware (string, yoke, pins) [×]",
    "fixture.stiffness": "every virtual fixture's stiffness [×]",
    "fixture.damping": "every virtual fixture's damping [×]",
    "fixture.tolerance": "every virtual fixture's dead band [×]",
    "operator.tremor_amplitude": "tremor amplitude, RMS per axis [m, master]",
    "operator.drift_amplitude": "drift amplitude, RMS per axis [m, master]",
    "operator.speed": "operator speed [-] (1 = the script's pace)",
    "operator.reaction_time": "operator reaction time before each move [s]",
}

#: Compiled scenes of this process, by path: a sweep worker compiles each scene once.
_COMPILED: dict[str, Any] = {}


@dataclass(frozen=True)
class Variation:
    """The parameters of one run."""

    parameters: Mapping[str, float] = field(default_factory=dict)
    operator: OperatorModel | None = None
    """None: the task's own scripted operator."""

    def __post_init__(self) -> None:
        unknown = sorted(set(self.parameters) - set(TARGETS))
        if unknown:
            raise InvalidInput(f"unknown variation target(s) {', '.join(unknown)}")

    def as_meta(self) -> dict[str, Any]:
        """Strict-JSON form for a log's metadata (:meth:`from_meta` reads it back)."""
        return {
            "parameters": {k: float(v) for k, v in sorted(self.parameters.items())},
            "operator": None if self.operator is None else self.operator.model_dump(mode="json"),
        }

    @classmethod
    def from_meta(cls, meta: Any) -> Variation:
        """The variation recorded by :meth:`as_meta`.

        Raises:
            InvalidInput: ``meta`` is not such a record.
        """
        from pydantic import ValidationError

        if not isinstance(meta, dict) or not isinstance(meta.get("parameters", {}), dict):
            raise InvalidInput(f"variation: expected {{parameters, operator}}, got {meta!r:.80}")
        params = meta.get("parameters", {})
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in params.values()):
            raise InvalidInput("variation.parameters: expected numbers")
        try:
            op = meta.get("operator")
            model = None if op is None else OperatorModel.model_validate(op)
        except ValidationError as exc:
            raise InvalidInput(f"variation.operator: {exc.errors()[0]['msg']}") from None
        return cls({str(k): float(v) for k, v in params.items()}, model)

    def _factor(self, target: str) -> float:
        return float(self.parameters.get(target, 1.0))

    @property
    def is_nominal(self) -> bool:
        return self.operator is None and not self.parameters

    # ------------------------------------------------------------------------------ task
    def task(self, task: Any) -> Any:
        """``task`` with the operator model and the fixture scale factors applied."""
        if self.is_nominal:
            return task
        changes: dict[str, Any] = {}
        if task.steps:
            changes["steps"] = tuple(self.task(s) for s in task.steps)
        if task.operator is not None:
            op = task.operator
            model = self.operator
            overrides = {
                k.split(".", 1)[1]: v
                for k, v in self.parameters.items()
                if k.startswith("operator.")
            }
            if model is not None or overrides:
                base = model or OperatorModel(
                    tremor_amplitude=op.tremor_amplitude,
                    tremor_frequency=tuple(op.tremor_frequency),
                    drift_amplitude=op.drift_amplitude,
                    drift_time_constant=op.drift_time_constant,
                )
                changes["operator"] = apply_operator(op, base.model_copy(update=overrides))
        scale = {k: self._factor(f"fixture.{k}") for k in ("stiffness", "damping", "tolerance")}
        if task.fixtures and any(v != 1.0 for v in scale.values()):
            changes["fixtures"] = tuple(
                f.with_spring(
                    dataclasses.replace(
                        f.spring, **{k: getattr(f.spring, k) * v for k, v in scale.items()}
                    )
                )
                for f in task.fixtures
            )
        return _replace(task, **changes) if changes else task

    # ------------------------------------------------------------------------- hydraulics
    def actuator_params(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """Every actuator's parameters with the hydraulic and friction factors applied."""
        f = self._factor
        static = f("friction.static") * f("friction.all")
        coulomb = f("friction.coulomb") * f("friction.all")
        out: dict[str, Any] = {}
        for name, p in params.items():
            valve = dataclasses.replace(
                p.valve,
                area_gradient=p.valve.area_gradient * f("hydraulics.valve_gain"),
                spool_gain=p.valve.spool_gain * f("hydraulics.spool_gain"),
                time_constant=p.valve.time_constant * f("hydraulics.valve_time_constant"),
            )
            supply = p.supply
            k = f("hydraulics.supply_pressure")
            if k != 1.0:
                supply = dataclasses.replace(supply, supply_pressure=supply.supply_pressure * k)
                if supply.max_pressure is not None:
                    supply = dataclasses.replace(
                        supply, max_pressure=max(supply.max_pressure, 1.2 * supply.supply_pressure)
                    )
            friction = dataclasses.replace(
                p.friction,
                static=p.friction.static * static,
                coulomb=p.friction.coulomb * coulomb,
            )
            out[name] = dataclasses.replace(
                p,
                bulk_modulus=p.bulk_modulus * f("hydraulics.bulk_modulus"),
                valve=valve,
                supply=supply,
                friction=friction,
            )
        return out

    # ------------------------------------------------------------------------------ model
    def compile(self, scene: Any) -> Any:
        """The compiled ``scene`` with :meth:`model` applied: compiled once per process, then
        copied per run (a copy of an MjModel is identical to a fresh compile)."""
        import copy

        from hapto_sim.hydraulics import compile_model
        from hapto_sim.kinematics.arm_model import ARM_JOINTS

        key = str(scene)
        if key not in _COMPILED:
            _COMPILED[key] = compile_model(scene)
        model = copy.copy(_COMPILED[key])
        self.model(model, frozenset(ARM_JOINTS))
        return model

    def model(self, model: Any, arm_joints: frozenset[str]) -> None:
        """Scale the mass and inertia of the moving hardware of ``model`` in place.

        The moving hardware is every body outside the arm that has a joint of its own, with its
        subtree (e.g. the insulator string and its yoke, the pins, the nut).
        """
        k = self._factor("payload.mass")
        if k == 1.0:
            return
        import numpy as np

        moving = np.zeros(model.nbody, dtype=bool)
        for j in range(model.njnt):
            if model.joint(j).name not in arm_joints:
                moving[model.jnt_bodyid[j]] = True
        for b in range(1, model.nbody):
            if moving[model.body_parentid[b]]:
                moving[b] = True
        # An arm body is never scaled, even if it sits below a hardware joint.
        for j in range(model.njnt):
            if model.joint(j).name in arm_joints:
                moving[model.jnt_bodyid[j]] = False
        model.body_mass[moving] *= k
        model.body_inertia[moving] *= k
