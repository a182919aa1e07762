"""The compiled hydraulic callback (hapto_sim.hydraulics.kernel) against the Python reference."""

from __future__ import annotations

import gc
import math
import struct
import warnings
import weakref

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hapto_sim.exceptions import InvalidInput, SimulationDiverged
from hapto_sim.hydraulics import (
    ActuatorParams,
    FrictionParams,
    HydraulicActuators,
    SupplyParams,
    ValveParams,
    callbacks,
    compile_model,
    installed,
    kernel,
    rig_cylinder,
)
from hapto_sim.hydraulics.step import actuator_derivatives, actuator_step
from hapto_sim.rig.sim import RIG_DIR, RigConfig

pytestmark = pytest.mark.skipif(
    not kernel.available(), reason=f"compiled kernel unavailable: {kernel.load_error()}"
)

RK4 = int(mujoco.mjtIntegrator.mjINT_RK4)

# Sized so that RK4, which integrates the orifice stiffness β/V·K_v·w·|x|·∂√Δp explicitly, is
# stable at dt = 1 ms (dt·that < 2.8) and the hydraulic resonance stays below ω·dt = 1.

#: Rotary vane: displacement [m³/rad], ±1 rad of travel.
VANE = ActuatorParams(
    area_a=2.0e-5,
    area_b=2.0e-5,
    stroke=2.0,
    line_volume_a=3.0e-4,
    line_volume_b=3.0e-4,
    bulk_modulus=689e6,
    origin=-1.0,
    rotary=True,
    friction=FrictionParams(coulomb=5.0, static=10.0, stribeck_velocity=0.05),
    valve=ValveParams(natural_frequency=2 * math.pi * 60.0, damping_ratio=0.7),
)
#: A single-rod cylinder with an overlapped valve and friction.
SINGLE_ROD = ActuatorParams(
    area_a=math.pi * 0.0125**2,
    area_b=math.pi * (0.0125**2 - 0.007**2),
    stroke=0.2,
    line_volume_a=3e-4,
    line_volume_b=3e-4,
    bulk_modulus=689e6,
    origin=-0.1,
    supply=SupplyParams(supply_pressure=21e6, tank_pressure=2e5),
    valve=ValveParams(overlap=2e-5),
    friction=FrictionParams(coulomb=300.0, static=600.0, stribeck_velocity=0.01),
)


def _bits(values: tuple[float, ...]) -> bytes:
    return struct.pack(f"{len(values)}d", *values)


# ----------------------------------------------------------------------------- one actuator
@st.composite
def actuator_params(draw: st.DrawFn) -> ActuatorParams:
    area_a = draw(st.floats(1e-5, 1e-2))
    supply_pressure = draw(st.floats(1e6, 3e7))
    spool_gain = draw(st.floats(1e-6, 1e-4))
    friction_c = draw(st.floats(0.0, 1e3))
    second_order = draw(st.booleans())
    return ActuatorParams(
        area_a=area_a,
        area_b=area_a * draw(st.floats(0.3, 1.0)),
        stroke=draw(st.floats(0.01, 1.0)),
        line_volume_a=draw(st.floats(1e-6, 1e-3)),
        line_volume_b=draw(st.floats(1e-6, 1e-3)),
        bulk_modulus=draw(st.floats(1e8, 2e9)),
        origin=draw(st.floats(-1.0, 1.0)),
        supply=SupplyParams(
            supply_pressure=supply_pressure,
            tank_pressure=draw(st.floats(0.0, 0.1)) * supply_pressure,
        ),
        valve=ValveParams(
            discharge_coefficient=draw(st.floats(0.3, 0.9)),
            fluid_density=draw(st.floats(700.0, 1000.0)),
            area_gradient=draw(st.floats(1e-3, 0.1)),
            spool_gain=spool_gain,
            time_constant=draw(st.floats(1e-3, 0.1)),
            overlap=draw(st.sampled_from([0.0, 0.05, 0.3])) * spool_gain * 10.0,
            natural_frequency=draw(st.floats(50.0, 2000.0)) if second_order else None,
            damping_ratio=draw(st.floats(0.1, 0.95)),
        ),
        friction=FrictionParams(
            coulomb=friction_c,
            static=friction_c + draw(st.sampled_from([0.0, 1.0, 500.0])),
            stribeck_velocity=draw(st.floats(1e-3, 0.1)),
        ).resolved(mass=draw(st.floats(0.1, 100.0)), dt=1e-3),
    )


STATE = {
    "x_sp": st.floats(-5e-3, 5e-3),
    "p1": st.floats(-5e7, 5e7),
    "p2": st.floats(-5e7, 5e7),
    "u": st.one_of(st.floats(-20.0, 20.0), st.just(float("nan"))),
    "y": st.floats(-0.5, 1.5),
    "velocity": st.one_of(st.floats(-3.0, 3.0), st.just(0.0)),
    "z": st.floats(-1e-3, 1e-3),
    "v_sp": st.floats(-1.0, 1.0),
}


@settings(max_examples=400, deadline=None)
@given(p=actuator_params(), dt=st.floats(1e-5, 5e-3), **STATE)
def test_step_matches_python_bitwise(
    p: ActuatorParams,
    x_sp: float,
    p1: float,
    p2: float,
    u: float,
    y: float,
    velocity: float,
    z: float,
    v_sp: float,
    dt: float,
) -> None:
    ref = actuator_step(x_sp, p1, p2, u, y, velocity, dt, p, z, v_sp)
    got = kernel.actuator_step(p, x_sp, p1, p2, u, y, velocity, dt, z, v_sp)
    assert all(math.isfinite(v) for v in got)
    assert _bits(got) == _bits(ref), (got, ref)


@settings(max_examples=400, deadline=None)
@given(p=actuator_params(), **STATE)
def test_derivatives_match_python_bitwise(
    p: ActuatorParams,
    x_sp: float,
    p1: float,
    p2: float,
    u: float,
    y: float,
    velocity: float,
    z: float,
    v_sp: float,
) -> None:
    ref = actuator_derivatives(x_sp, p1, p2, u, y, velocity, p, z, v_sp)
    got = kernel.actuator_derivatives(p, x_sp, p1, p2, u, y, velocity, z, v_sp)
    assert _bits(got) == _bits(ref), (got, ref)


def test_packed_parameters_follow_the_c_layout() -> None:
    assert len(kernel.pack(rig_cylinder())) == len(kernel.PARAM_NAMES)
    # A wrong parameter changes the result: the packing is read, not ignored.
    p = list(kernel.pack(rig_cylinder()))
    base = kernel.actuator_step(p, 1e-4, 9e6, 8e6, 3.0, 0.1, 0.05, 1e-3)
    p[kernel.PARAM_NAMES.index("bulk_modulus")] *= 2.0
    assert kernel.actuator_step(p, 1e-4, 9e6, 8e6, 3.0, 0.1, 0.05, 1e-3) != base


# ----------------------------------------------------------------------------- MuJoCo runs
def chain_xml(n: int, integrator: str) -> str:
    """A serial chain of ``n`` joints alternating slide/hinge, one hydraulic actuator each."""
    actearly = "false" if integrator == "RK4" else "true"
    body = ""
    for i in reversed(range(n)):
        if i % 2 == 0:
            joint = f'<joint name="j{i}" type="slide" axis="1 0 0" damping="250" range="-0.1 0.1"/>'
        else:
            joint = f'<joint name="j{i}" type="hinge" axis="0 0 1" damping="50" range="-1 1"/>'
        body = (
            f'<body pos="0.15 0 0">{joint}'
            '<geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.02" mass="5"/>'
            f"{body}</body>"
        )
    acts = "".join(
        f'<general name="a{i}" joint="j{i}" dyntype="user" actdim="6" gaintype="fixed" '
        f'gainprm="1" biastype="none" ctrllimited="true" ctrlrange="-10 10" actearly="{actearly}"/>'
        for i in range(n)
    )
    return (
        f'<mujoco><option timestep="0.001" integrator="{integrator}" gravity="0 0 -9.81"/>'
        f"<worldbody>{body}</worldbody><actuator>{acts}</actuator></mujoco>"
    )


def chain(integrator: str = "implicitfast") -> tuple[mujoco.MjModel, HydraulicActuators]:
    model = compile_model(chain_xml(6, integrator))
    params = {f"a{i}": (SINGLE_ROD if i % 2 == 0 else VANE) for i in range(6)}
    params["a2"] = rig_cylinder()
    return model, HydraulicActuators(model, params)


def rig(integrator: str = "implicitfast") -> tuple[mujoco.MjModel, HydraulicActuators]:
    def edit(spec: mujoco.MjSpec) -> None:
        if integrator == "RK4":
            spec.option.integrator = RK4
            spec.actuator("valve").actearly = False

    model = compile_model(RIG_DIR / "scene.xml", edit=edit)
    return model, HydraulicActuators(model, {"valve": RigConfig().cylinder()})


class Run:
    """One MjData of a model, driven by a sinusoidal valve input per actuator."""

    def __init__(self, model: mujoco.MjModel, ha: HydraulicActuators) -> None:
        self.model, self.ha = model, ha
        self.data = mujoco.MjData(model)
        ha.reset(self.data)
        self.k = 0
        self.rows: list[np.ndarray] = []

    def step(self) -> None:
        d = self.data
        for j, i in enumerate(self.ha.actuator_ids):
            d.ctrl[i] = 4.0 * math.sin(0.003 * (j + 1) * self.k + j)
        self.ha.step(d)
        self.k += 1
        self.rows.append(np.concatenate([d.qpos, d.qvel, d.act, d.actuator_force]))

    def trajectory(self) -> np.ndarray:
        counts = self.data.warning
        for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL):
            assert counts[int(w)].number == 0, "MuJoCo reset an unstable simulation"
        return np.array(self.rows)


def _trajectory(factory, integrator: str, backend: str, steps: int = 2000) -> np.ndarray:
    model, ha = factory(integrator)
    run = Run(model, ha)
    with installed(backend=backend):
        assert callbacks.active_backend() == backend
        for _ in range(steps):
            run.step()
    return run.trajectory()


@pytest.mark.parametrize("integrator", ["implicitfast", "RK4"])
@pytest.mark.parametrize("factory", [rig, chain], ids=["rig", "chain6"])
def test_mujoco_runs_match_python(factory, integrator: str) -> None:
    ref = _trajectory(factory, integrator, "python")
    got = _trajectory(factory, integrator, "c")
    assert np.all(np.isfinite(ref))
    assert np.ptp(ref[:, 0]) > 1e-4  # the actuators actually move something
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=0.0)
    assert np.array_equal(got, ref)  # by construction the two paths agree bitwise


def test_interleaved_models_match_each_alone_on_c() -> None:
    runs_alone = []
    with installed(backend="c"):
        for factory, integ in ((rig, "implicitfast"), (chain, "implicitfast"), (chain, "RK4")):
            run = Run(*factory(integ))
            for _ in range(1000):
                run.step()
            runs_alone.append(run.trajectory())
        runs = [Run(*rig()), Run(*chain()), Run(*chain("RK4"))]
        for _ in range(1000):
            for run in runs:
                run.step()
    for run, alone in zip(runs, runs_alone, strict=True):
        assert np.array_equal(run.trajectory(), alone)


def test_unregistered_model_keeps_its_activations_on_c() -> None:
    model = compile_model(chain_xml(6, "implicitfast"))  # no HydraulicActuators
    data = mujoco.MjData(model)
    start = np.tile([1e-5, 9e6, 8e6, 0.0, 0.0, 0.0], 6) + np.arange(36) * 1e-3
    data.act[:] = start
    data.ctrl[:] = 3.0
    _, ha = chain()  # another model registered, so the kernel is busy
    assert not kernel.is_registered(model) and kernel.is_registered(ha.model)
    with installed(backend="c"):
        for _ in range(10):
            mujoco.mj_step(model, data)
    np.testing.assert_array_equal(data.act, start)
    assert data.qpos[0] != 0.0  # the model did step (its small forces moved it)
    # A direct call for an unknown model returns 0 and writes nothing.
    data.act_dot[:] = 7.0
    assert kernel.callback_pointer()(model._address, data._address, 5) == 0.0
    np.testing.assert_array_equal(data.act_dot, 7.0)


class _WeakKernelHandler:
    """A kernel-capable handler that does not keep its model alive."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self._model = weakref.ref(model)

    def act_dyn(self, model: mujoco.MjModel, data: mujoco.MjData, actuator_id: int) -> None:
        pass

    def kernel_register(self) -> bool:
        kernel.register_arrays(self._model(), [5], [20], [rig_cylinder()])
        return True


def test_registry_follows_close_replacement_and_garbage_collection() -> None:
    model, ha = chain()
    assert kernel.is_registered(model)
    ha.close()
    assert not kernel.is_registered(model)
    ha = HydraulicActuators(model, {"a0": rig_cylinder()})  # re-register, fewer actuators
    assert kernel.is_registered(model)
    callbacks.register(model, _PythonOnly())  # a replacement that cannot use C leaves it
    assert not kernel.is_registered(model)
    callbacks.unregister(model)

    # A freed model leaves the C registry (its address could be reused by the next model).
    model = compile_model(chain_xml(6, "implicitfast"))
    callbacks.register(model, _WeakKernelHandler(model))
    assert kernel.is_registered(model)
    before = kernel.registered_count()
    del model
    gc.collect()
    assert kernel.registered_count() == before - 1


# ----------------------------------------------------------------------------- backends
class _PythonOnly:
    """A handler without ``kernel_register``: only the Python dispatcher can serve it."""

    def __init__(self) -> None:
        self.calls = 0

    def act_dyn(self, model: mujoco.MjModel, data: mujoco.MjData, actuator_id: int) -> None:
        self.calls += 1


def test_auto_uses_c_unless_a_handler_cannot() -> None:
    chain()
    with installed(backend="auto"):
        assert callbacks.active_backend() == "c"
        other = compile_model(chain_xml(1, "implicitfast"))
        handler = _PythonOnly()
        try:
            callbacks.register(other, handler)
            assert callbacks.active_backend() == "python"  # re-decided on registration
            mujoco.mj_step(other, mujoco.MjData(other))
            assert handler.calls == 1
            with pytest.raises(InvalidInput, match="cannot use the compiled kernel"):
                with installed(backend="c"):
                    pass
        finally:
            callbacks.unregister(other)
        assert callbacks.active_backend() == "c"
        with installed(backend="c"):
            with pytest.raises(InvalidInput, match="'c' backend is installed"):
                callbacks.register(other, _PythonOnly())
            assert callbacks.handler_for(other) is None
            assert callbacks.active_backend() == "c"
    assert callbacks.active_backend() is None
    assert mujoco.get_mjcb_act_dyn() is None


def test_backend_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(callbacks.BACKEND_ENV, "python")
    with installed():
        assert callbacks.active_backend() == "python"
        with installed():  # nested blocks inherit
            assert callbacks.active_backend() == "python"
        with installed(backend="c"):
            assert callbacks.active_backend() == "c"
            assert callbacks.is_installed()
        assert callbacks.active_backend() == "python"
    monkeypatch.setenv(callbacks.BACKEND_ENV, "fortran")
    with pytest.raises(InvalidInput, match="HAPTO_SIM_HYDRAULICS_BACKEND"):
        with installed():
            pass
    with pytest.raises(InvalidInput, match="unknown hydraulics backend"):
        with installed(backend="cuda"):  # type: ignore[arg-type]
            pass
    assert mujoco.get_mjcb_act_dyn() is None


def test_installed_stills_mujocos_timers_and_leaves_a_foreign_clock_alone() -> None:
    """While installed, MuJoCo's profiling timers read the kernel's constant clock (no clock
    reads in mj_step); afterwards the clock is MuJoCo's own again, and another library's
    ``mjcb_time`` is never replaced or removed."""
    model, _hydraulics = chain()
    data = mujoco.MjData(model)
    with installed():
        assert mujoco.get_mjcb_time() is kernel.clock_pointer()
        mujoco.mj_step(model, data, 5)
        assert data.timer[mujoco.mjtTimer.mjTIMER_STEP].number == 5
        assert data.timer[mujoco.mjtTimer.mjTIMER_STEP].duration == 0.0
        with callbacks.suspended():
            assert mujoco.get_mjcb_time() is None
        assert mujoco.get_mjcb_time() is kernel.clock_pointer()
    assert mujoco.get_mjcb_time() is None
    mujoco.mj_step(model, data)
    assert data.timer[mujoco.mjtTimer.mjTIMER_STEP].duration > 0.0
    foreign = kernel.TIME_TYPE(lambda: 1.0)
    mujoco.set_mjcb_time(foreign)
    try:
        with installed():
            assert mujoco.get_mjcb_time() is foreign
        assert mujoco.get_mjcb_time() is foreign
    finally:
        mujoco.set_mjcb_time(None)


def test_compiling_under_the_c_callback() -> None:
    """MuJoCo compiles fine with the C callback set (unlike a Python one); compile_model still
    suspends it, and restores it."""
    mujoco.set_mjcb_act_dyn(kernel.callback_pointer())
    try:
        assert mujoco.MjModel.from_xml_path(str(RIG_DIR / "scene.xml")).nu == 3
    finally:
        mujoco.set_mjcb_act_dyn(None)
    with installed(backend="c"):
        with callbacks.suspended():
            assert mujoco.get_mjcb_act_dyn() is None
        model = compile_model(RIG_DIR / "scene.xml")
        assert callbacks.active_backend() == "c"
    assert model.nu == 3


def test_missing_library_falls_back_to_python(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("_lib", "_callback", "_pending", "_load_error"):
        monkeypatch.setattr(kernel, name, None)
    monkeypatch.setattr(kernel, "_loaded", False)
    monkeypatch.setattr(kernel, "library_path", lambda: None)
    with pytest.warns(RuntimeWarning, match="using the Python callbacks"):
        assert not kernel.available()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once only
        assert not kernel.available()
    model, ha = chain()
    try:
        assert not kernel.is_registered(model)
        run = Run(model, ha)
        with installed():
            assert callbacks.active_backend() == "python"
            for _ in range(50):
                run.step()
        assert abs(run.data.qvel).max() > 0.0
        with pytest.raises(InvalidInput, match="unavailable"):
            with installed(backend="c"):
                pass
    finally:
        ha.close()


# ----------------------------------------------------------------------------- divergence
@pytest.mark.parametrize("backend", ["python", "c"])
def test_divergence_names_the_actuator(backend: str) -> None:
    model, ha = chain()
    data = mujoco.MjData(model)
    ha.reset(data)
    data.ctrl[:] = 1.0
    adr = ha.act_adrs[ha.index("a3")]
    data.act[adr + 2] = float("nan")
    with installed(backend=backend), pytest.raises(SimulationDiverged, match="'a3'.*t = 0 s"):
        ha.step(data)
    if backend == "c":
        # Nothing non-finite was written into act_dot; the other actuators advanced.
        assert np.all(np.isfinite(data.act_dot))
        np.testing.assert_array_equal(data.act_dot[adr : adr + 6], 0.0)
        assert data.act[ha.act_adrs[0]] != 0.0
        ha.check(data)  # the record was consumed


def test_non_finite_derivative_is_recorded_not_written() -> None:
    model, ha = chain("RK4")  # derivative mode: no pressure clamp after the derivative
    data = mujoco.MjData(model)
    ha.reset(data)
    mujoco.mj_forward(model, data)
    i = ha.actuator_ids[ha.index("a4")]
    data.actuator_velocity[i] = 1e300  # finite input, overflowing pressure derivative
    data.act_dot[:] = 0.0
    callback = kernel.callback_pointer()
    for a in ha.actuator_ids:  # as MuJoCo calls it: the work happens on the last
        callback(model._address, data._address, a)
    assert np.all(np.isfinite(data.act_dot))
    np.testing.assert_array_equal(data.act_dot[ha.act_adrs[4] : ha.act_adrs[4] + 6], 0.0)
    with pytest.raises(SimulationDiverged, match="'a4'.*act_dot"):
        callbacks.check(model, data)
    callbacks.check(model, data)  # consumed


def test_registry_grows_and_shrinks_over_many_models() -> None:
    base = kernel.registered_count()
    models = [compile_model(chain_xml(1, "implicitfast")) for _ in range(40)]
    try:
        for m in models:
            kernel.register_arrays(m, [0], [0], [rig_cylinder()])
        assert kernel.registered_count() == base + 40
        for m in models[::2]:
            assert kernel.unregister(m)
        assert not kernel.unregister(models[0])  # already gone
        assert kernel.registered_count() == base + 20
        assert all(kernel.is_registered(m) != (k % 2 == 0) for k, m in enumerate(models))
        # Freed slots are reused, and every remaining model still steps on C.
        for m in models[::2]:
            kernel.register_arrays(m, [0], [0], [rig_cylinder()])
        with installed(backend="c"):
            for m in models:
                d = mujoco.MjData(m)
                d.act[:] = [0.0, 8.6e6, 8.6e6, 0.0, 0.0, 0.0]
                d.ctrl[0] = 5.0
                mujoco.mj_step(m, d)
                assert d.act[0] > 0.0  # the spool moved
    finally:
        for m in models:
            kernel.unregister(m)
    assert kernel.registered_count() == base
    # Models freed while registered leave the registry by themselves.
    for m in models:
        kernel.register_arrays(m, [0], [0], [rig_cylinder()])
    assert kernel.registered_count() == base + 40
    del models, m, d
    gc.collect()
    assert kernel.registered_count() == base
