/* Compiled fast path of the hydraulic actuator callback (hapto_sim.hydraulics.kernel).
 *
 * The same math, in the same operation order, as the Python reference:
 *   hapto_sim/hydraulics/step.py    actuator_step, actuator_derivatives   (3.2)-(3.11)
 *   hapto_sim/hydraulics/valve.py   spool_step, port_opening, valve_flows, orifice_root(_slope)
 *   hapto_sim/hydraulics/cylinder.py  piston_position, chamber_volumes
 *   hapto_sim/hydraulics/friction.py  stribeck_curve, bristle_step, bristle_rate
 *   hapto_sim/hydraulics/adapter.py HydraulicActuators.act_dyn (dispatch and act_dot layout)
 * so that both paths give bitwise identical trajectories (compile with -ffp-contract=off, never
 * -ffast-math). Any change to the Python reference must be mirrored here; the tests in
 * tests/test_hydraulics_kernel.py compare the two.
 *
 * C99, no dependency besides the MuJoCo headers (only struct fields are read; libmujoco is not
 * linked). Loaded with ctypes; no CPython API. Not thread-safe (neither is the Python path).
 */

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mjdata.h>
#include <mujoco/mjmodel.h>
#include <mujoco/mjtype.h>

#if defined(_WIN32)
#define HAPTO_API __declspec(dllexport)
#else
#define HAPTO_API __attribute__((visibility("default")))
#endif

#include "_kernel_params.h"

HAPTO_API int hapto_param_count(void) { return P_COUNT; }

/* Mode flags of a registered model. */
#define HAPTO_MODE_AUTO 0  /* from m->opt.integrator, as adapter.act_dyn */
#define HAPTO_MODE_STEP 1  /* always the semi-implicit step, act_dot = (state' - state)/dt */
#define HAPTO_MODE_DERIV 2 /* always the true derivatives (RK4 mode) */

/* Failure kinds recorded for Python (kernel.check). */
#define HAPTO_FAIL_NONE 0
#define HAPTO_FAIL_INPUT 1  /* non-finite length, velocity or state */
#define HAPTO_FAIL_OUTPUT 2 /* non-finite derivative */

/* ------------------------------------------------------------------------------ the physics */
static double saturate(double value, double limit) {
  if (value != value) return 0.0; /* NaN: a valve with no valid command closes */
  return value > limit ? limit : (value < -limit ? -limit : value);
}

static double spool_derivative(double x_sp, double u, const double* p) {
  u = saturate(u, p[P_MAX_VOLTAGE]);
  return (-x_sp + p[P_SPOOL_GAIN] * u) / p[P_TIME_CONSTANT];
}

static double spool_step(double x_sp, double u, double dt, const double* p) {
  double target = p[P_SPOOL_GAIN] * saturate(u, p[P_MAX_VOLTAGE]);
  double x_new = target + (x_sp - target) * exp(-dt / p[P_TIME_CONSTANT]);
  return saturate(x_new, p[P_SPOOL_LIMIT]);
}

static double port_opening(double x_sp, const double* p) {
  double x = saturate(x_sp, p[P_SPOOL_LIMIT]);
  if (p[P_OVERLAP] == 0.0) return x;
  double excess = fabs(x) - p[P_OVERLAP];
  return excess > 0.0 ? copysign(excess, x) : 0.0;
}

static double orifice_root(double dp, const double* p) {
  double lam = p[P_LAMINAR_PRESSURE];
  return dp / sqrt(sqrt(dp * dp + lam * lam));
}

static double orifice_root_slope(double dp, const double* p) {
  double lam = p[P_LAMINAR_PRESSURE];
  double s = dp * dp + lam * lam;
  return (0.5 * dp * dp + lam * lam) / (s * sqrt(sqrt(s)));
}

static void chamber_pressure_drops(double x_open, double p1, double p2, const double* p,
                                   double* dp1, double* dp2) {
  double ps = p[P_SUPPLY_PRESSURE], pr = p[P_TANK_PRESSURE];
  if (x_open >= 0.0) {
    *dp1 = ps - p1;
    *dp2 = p2 - pr;
  } else {
    *dp1 = p1 - pr;
    *dp2 = ps - p2;
  }
}

static void valve_flows(double x_sp, double p1, double p2, const double* p, double* q1,
                        double* q2) {
  double x = port_opening(x_sp, p);
  if (x == 0.0) {
    *q1 = 0.0;
    *q2 = 0.0;
    return;
  }
  double dp1, dp2;
  chamber_pressure_drops(x, p1, p2, p, &dp1, &dp2);
  double kx = p[P_FLOW_GAIN] * p[P_AREA_GRADIENT] * fabs(x);
  double sign = x > 0.0 ? 1.0 : -1.0;
  *q1 = sign * kx * orifice_root(dp1, p);
  *q2 = sign * kx * orifice_root(dp2, p);
}

static double piston_position(double length, const double* p) {
  double y = length - p[P_ORIGIN];
  return y < 0.0 ? 0.0 : (y > p[P_STROKE] ? p[P_STROKE] : y);
}

/* Python's max(a, b): b if b > a else a (also for NaN). */
static double py_max(double a, double b) { return b > a ? b : a; }

static void chamber_volumes(double y, const double* p, double* v1, double* v2) {
  double a = p[P_AREA_A] * y + p[P_LINE_VOLUME_A];
  double b = p[P_AREA_B] * (p[P_STROKE] - y) + p[P_LINE_VOLUME_B];
  *v1 = py_max(a, p[P_MIN_VOLUME_FRACTION] * p[P_LINE_VOLUME_A]);
  *v2 = py_max(b, p[P_MIN_VOLUME_FRACTION] * p[P_LINE_VOLUME_B]);
}

static double clamp_pressure(double pressure, const double* p) {
  double lo = p[P_P_MIN], hi = p[P_P_MAX];
  if (!(pressure >= lo)) return lo; /* also catches NaN */
  return pressure > hi ? hi : pressure;
}

/* friction.bristle_rate */
static double bristle_rate(double z, double velocity, const double* p) {
  if (p[P_FRICTION_STATIC] == 0.0) return 0.0;
  double k = p[P_STICK_STIFFNESS];
  double z_max = stribeck_curve(velocity, p) / k;
  if (fabs(z) < z_max || z * velocity <= 0.0) return velocity;
  double rate = fabs(velocity) / z_max;
  double cap = p[P_STICK_DAMPING] != 0.0 ? k / p[P_STICK_DAMPING] : rate;
  if (rate > cap) rate = cap;
  return -copysign(rate * (fabs(z) - z_max), z);
}

/* valve.spool_step_second_order: out = (x_sp', v_sp'). */
static void spool_step_second_order(double x_sp, double v_sp, double u, double dt,
                                    const double* p, double* x_out, double* v_out) {
  double w = p[P_VALVE_OMEGA];
  double zeta = p[P_VALVE_ZETA];
  double target = p[P_SPOOL_GAIN] * saturate(u, p[P_MAX_VOLTAGE]);
  double sigma = zeta * w;
  double wd = w * sqrt(1.0 - zeta * zeta);
  double e0 = x_sp - target;
  double decay = exp(-sigma * dt);
  double c = cos(wd * dt);
  double s = sin(wd * dt);
  double e = decay * (e0 * c + (v_sp + sigma * e0) / wd * s);
  double v = decay * (v_sp * c - (w * w * e0 + sigma * v_sp) / wd * s);
  double x_new = target + e;
  double limit = p[P_SPOOL_LIMIT];
  if (x_new > limit || x_new < -limit) {
    *x_out = saturate(x_new, limit);
    *v_out = 0.0;
  } else {
    *x_out = x_new;
    *v_out = v;
  }
}

/* valve.spool_acceleration */
static double spool_acceleration(double x_sp, double v_sp, double u, const double* p) {
  double w = p[P_VALVE_OMEGA];
  double target = p[P_SPOOL_GAIN] * saturate(u, p[P_MAX_VOLTAGE]);
  return w * w * (target - x_sp) - 2.0 * p[P_VALVE_ZETA] * w * v_sp;
}

/* step.actuator_step: state = (x_sp, P1, P2, z, v_sp); out = (x_sp', P1', P2', force', z', v_sp'). */
static void actuator_step(const double* p, const double* state, double u, double y,
                          double velocity, double dt, double* out) {
  double x_sp = state[0], p1 = state[1], p2 = state[2], z = state[3], v_sp = state[4];
  double x_new, v_new;
  if (p[P_VALVE_OMEGA] == 0.0) {
    x_new = spool_step(x_sp, u, dt, p);
    v_new = 0.0;
  } else {
    spool_step_second_order(x_sp, v_sp, u, dt, p, &x_new, &v_new);
  }
  double x_mid = 0.5 * (x_sp + x_new);
  double q1, q2, v1, v2, j1, j2;
  valve_flows(x_mid, p1, p2, p, &q1, &q2);
  chamber_volumes(y, p, &v1, &v2);
  double beta = p[P_BULK_MODULUS];
  double f1 = beta / v1 * (q1 - p[P_AREA_A] * velocity);
  double f2 = beta / v2 * (-q2 + p[P_AREA_B] * velocity);
  double x_open = port_opening(x_mid, p);
  if (x_open != 0.0) {
    double dp1, dp2;
    chamber_pressure_drops(x_open, p1, p2, p, &dp1, &dp2);
    double kx = p[P_FLOW_GAIN] * p[P_AREA_GRADIENT] * fabs(x_open);
    j1 = -beta / v1 * kx * orifice_root_slope(dp1, p);
    j2 = -beta / v2 * kx * orifice_root_slope(dp2, p);
  } else {
    j1 = 0.0;
    j2 = 0.0;
  }
  double p1_new = clamp_pressure(p1 + dt * f1 / (1.0 - dt * j1), p);
  double p2_new = clamp_pressure(p2 + dt * f2 / (1.0 - dt * j2), p);
  double z_new, friction;
  bristle_step(z, velocity, dt, p, &z_new, &friction);
  out[0] = x_new;
  out[1] = p1_new;
  out[2] = p2_new;
  out[3] = (p[P_AREA_A] * p1_new - p[P_AREA_B] * p2_new) - friction;
  out[4] = z_new;
  out[5] = v_new;
}

/* step.actuator_derivatives: state = (x_sp, P1, P2, z, v_sp);
 * out = (xdot_sp, P1dot, P2dot, zdot, v_sp dot). */
static void actuator_derivatives(const double* p, const double* state, double u, double y,
                                 double velocity, double* out) {
  double x_sp = state[0], p1 = state[1], p2 = state[2], z = state[3], v_sp = state[4];
  double q1, q2, v1, v2;
  valve_flows(x_sp, p1, p2, p, &q1, &q2);
  chamber_volumes(y, p, &v1, &v2);
  double beta = p[P_BULK_MODULUS];
  out[1] = beta / v1 * (q1 - p[P_AREA_A] * velocity);
  out[2] = beta / v2 * (-q2 + p[P_AREA_B] * velocity);
  out[3] = bristle_rate(z, velocity, p);
  if (p[P_VALVE_OMEGA] == 0.0) {
    out[0] = spool_derivative(x_sp, u, p);
    out[4] = 0.0;
  } else {
    out[0] = v_sp;
    out[4] = spool_acceleration(x_sp, v_sp, u, p);
  }
}

/* Test entry points: one actuator, as step.actuator_step / actuator_derivatives.
 * state = (x_sp, P1, P2, z, v_sp); y is the piston position (already clamped), not the length. */
HAPTO_API void hapto_actuator_step(const double* params, const double* state, double u, double y,
                                   double velocity, double dt, double* out) {
  actuator_step(params, state, u, y, velocity, dt, out);
}

HAPTO_API void hapto_actuator_derivatives(const double* params, const double* state, double u,
                                          double y, double velocity, double* out) {
  actuator_derivatives(params, state, u, y, velocity, out);
}

/* ------------------------------------------------------------------------------ registry */
typedef struct {
  const mjModel* model; /* key; NULL = free slot */
  int n;                /* number of hydraulic actuators */
  int last_id;          /* largest actuator id: the call that does the work */
  int mode;             /* HAPTO_MODE_* */
  int* ids;             /* actuator ids (n) */
  int* adrs;            /* activation addresses (n) */
  double* params;       /* n x P_COUNT */
  /* first failure since the last hapto_take_failure */
  int fail_kind;        /* HAPTO_FAIL_* */
  int fail_index;       /* position in ids */
  double fail_time;     /* d->time [s] */
  const mjData* fail_data;
  double fail_values[6]; /* length, velocity, x_sp, P1, P2, F (input) or 4 derivatives, x_sp, v */
} Entry;

static Entry* g_entries = NULL;
static int g_count = 0;    /* slots in use or free, [0, g_count) */
static int g_capacity = 0;
static int g_cache = -1;   /* index of the last entry found */

/* Number of registered models with an unread failure: Python polls it after each step (a plain
 * int read through ctypes, far cheaper than a function call). */
HAPTO_API int hapto_failure_pending = 0;

static void entry_free(Entry* e) {
  if (e->fail_kind != HAPTO_FAIL_NONE && hapto_failure_pending > 0) hapto_failure_pending--;
  free(e->ids);
  free(e->adrs);
  free(e->params);
  memset(e, 0, sizeof(*e));
}

static Entry* find(const mjModel* m) {
  if (g_cache >= 0 && g_cache < g_count && g_entries[g_cache].model == m) return &g_entries[g_cache];
  for (int k = 0; k < g_count; k++) {
    if (g_entries[k].model == m) {
      g_cache = k;
      return &g_entries[k];
    }
  }
  return NULL;
}

/* Register (or replace) the hydraulic actuators of model m. Returns 0 on success, -1 on a bad
 * argument, -2 if out of memory. params is n x hapto_param_count() doubles (copied). */
HAPTO_API int hapto_register(const mjModel* m, int n, const int* ids, const int* adrs,
                             const double* params, int mode) {
  if (m == NULL || n <= 0 || ids == NULL || adrs == NULL || params == NULL) return -1;
  if (mode < HAPTO_MODE_AUTO || mode > HAPTO_MODE_DERIV) return -1;
  Entry e;
  memset(&e, 0, sizeof(e));
  e.ids = (int*)malloc(sizeof(int) * (size_t)n);
  e.adrs = (int*)malloc(sizeof(int) * (size_t)n);
  e.params = (double*)malloc(sizeof(double) * (size_t)n * P_COUNT);
  if (e.ids == NULL || e.adrs == NULL || e.params == NULL) {
    entry_free(&e);
    return -2;
  }
  memcpy(e.ids, ids, sizeof(int) * (size_t)n);
  memcpy(e.adrs, adrs, sizeof(int) * (size_t)n);
  memcpy(e.params, params, sizeof(double) * (size_t)n * P_COUNT);
  e.model = m;
  e.n = n;
  e.mode = mode;
  e.last_id = ids[0];
  for (int k = 1; k < n; k++) {
    if (ids[k] > e.last_id) e.last_id = ids[k];
  }
  Entry* old = find(m);
  if (old != NULL) {
    entry_free(old);
    *old = e;
    return 0;
  }
  for (int k = 0; k < g_count; k++) { /* reuse a free slot */
    if (g_entries[k].model == NULL) {
      g_entries[k] = e;
      return 0;
    }
  }
  if (g_count == g_capacity) {
    int cap = g_capacity ? 2 * g_capacity : 8;
    Entry* grown = (Entry*)realloc(g_entries, sizeof(Entry) * (size_t)cap);
    if (grown == NULL) {
      entry_free(&e);
      return -2;
    }
    g_entries = grown;
    g_capacity = cap;
  }
  g_entries[g_count++] = e;
  return 0;
}

/* Forget model m (no-op if unknown). Returns 1 if it was registered. */
HAPTO_API int hapto_unregister(const mjModel* m) {
  Entry* e = find(m);
  if (e == NULL) return 0;
  entry_free(e);
  while (g_count > 0 && g_entries[g_count - 1].model == NULL) g_count--;
  if (g_count == 0) {
    free(g_entries);
    g_entries = NULL;
    g_capacity = 0;
  }
  g_cache = -1;
  return 1;
}

/* Number of registered models. */
HAPTO_API int hapto_registered_count(void) {
  int c = 0;
  for (int k = 0; k < g_count; k++) c += g_entries[k].model != NULL;
  return c;
}

HAPTO_API int hapto_is_registered(const mjModel* m) { return find(m) != NULL; }

/* Read and clear the first failure recorded for m. Returns its HAPTO_FAIL_* kind (0 = none);
 * fills index (position in the registered ids), time [s], the mjData pointer and 6 values. */
HAPTO_API int hapto_take_failure(const mjModel* m, int* index, double* time, const mjData** data,
                                 double* values) {
  Entry* e = find(m);
  if (e == NULL || e->fail_kind == HAPTO_FAIL_NONE) return HAPTO_FAIL_NONE;
  int kind = e->fail_kind;
  if (index) *index = e->fail_index;
  if (time) *time = e->fail_time;
  if (data) *data = e->fail_data;
  if (values) memcpy(values, e->fail_values, sizeof(e->fail_values));
  e->fail_kind = HAPTO_FAIL_NONE;
  if (hapto_failure_pending > 0) hapto_failure_pending--;
  return kind;
}

/* 1 if any registered model has an unread failure (as hapto_failure_pending != 0). */
HAPTO_API int hapto_any_failure(void) { return hapto_failure_pending != 0; }

static void record(Entry* e, const mjData* d, int kind, int k, const double* values) {
  if (e->fail_kind != HAPTO_FAIL_NONE) return; /* keep the first */
  hapto_failure_pending++;
  e->fail_kind = kind;
  e->fail_index = k;
  e->fail_time = d->time;
  e->fail_data = d;
  memcpy(e->fail_values, values, sizeof(e->fail_values));
}

/* --------------------------------------------------------------------------------- clock */
/* mjcb_time while the callbacks are installed: MuJoCo's profiling timers (mjData.timer) read the
 * clock about 30 times per mj_step, some 0.5 µs of a 20 µs step. A constant clock turns that
 * into plain calls; the physics never reads the timers. */
HAPTO_API mjtNum hapto_no_clock(void) { return 0; }

/* ------------------------------------------------------------------------------ callback */
/* mjcb_act_dyn: as HydraulicActuators.act_dyn. Does every actuator of the model on the last
 * one's call and writes act_dot; returns 0 (ignored by MuJoCo for actdim > 1). An actuator whose
 * inputs or outputs are not finite keeps act_dot = 0 (MuJoCo zeroed it) and the failure is
 * recorded for kernel.check. */
HAPTO_API mjtNum hapto_act_dyn(const mjModel* m, const mjData* d, int id) {
  Entry* e = find(m);
  if (e == NULL || id != e->last_id) return 0;
  const double* act = d->act;
  const double* ctrl = d->ctrl;
  const double* length = d->actuator_length;
  const double* velocity = d->actuator_velocity;
  double* act_dot = d->act_dot;
  double dt = m->opt.timestep;
  int single_stage;
  if (e->mode == HAPTO_MODE_AUTO) {
    int integ = m->opt.integrator;
    single_stage = integ == mjINT_EULER || integ == mjINT_IMPLICIT || integ == mjINT_IMPLICITFAST;
  } else {
    single_stage = e->mode == HAPTO_MODE_STEP;
  }
  for (int k = 0; k < e->n; k++) {
    int i = e->ids[k];
    int a = e->adrs[k];
    const double* p = e->params + (size_t)k * P_COUNT;
    /* activation layout (adapter.ACT_*): x_sp, P1, P2, z, v_sp, force (MuJoCo's force input is
     * the last activation) */
    double x_sp = act[a], p1 = act[a + 1], p2 = act[a + 2], z = act[a + 3];
    double v_sp = act[a + 4], force = act[a + 5];
    double v = velocity[i];
    double d0, d1, d2, d3, d4, d5;
    if (!isfinite(length[i] + v + x_sp + p1 + p2 + z + v_sp)) {
      double values[6] = {length[i], v, x_sp, p1, p2, force};
      record(e, d, HAPTO_FAIL_INPUT, k, values);
      continue;
    }
    double y = piston_position(length[i], p);
    double state[5] = {x_sp, p1, p2, z, v_sp};
    if (single_stage) {
      double out[6];
      actuator_step(p, state, ctrl[i], y, v, dt, out);
      d0 = (out[0] - x_sp) / dt;
      d1 = (out[1] - p1) / dt;
      d2 = (out[2] - p2) / dt;
      d3 = (out[3] - force) / dt;
      d4 = (out[4] - z) / dt;
      d5 = (out[5] - v_sp) / dt;
    } else {
      double out[5];
      actuator_derivatives(p, state, ctrl[i], y, v, out);
      d0 = out[0];
      d1 = out[1];
      d2 = out[2];
      d4 = out[3];
      d5 = out[4];
      d3 = p[P_AREA_A] * d1 - p[P_AREA_B] * d2 - p[P_STICK_STIFFNESS] * d4;
    }
    if (!isfinite(d0 + d1 + d2 + d3 + d4 + d5)) {
      double values[6] = {d0, d1, d2, d3, x_sp, v};
      record(e, d, HAPTO_FAIL_OUTPUT, k, values);
      continue;
    }
    act_dot[a] = d0;
    act_dot[a + 1] = d1;
    act_dot[a + 2] = d2;
    act_dot[a + 3] = d4;
    act_dot[a + 4] = d5;
    act_dot[a + 5] = d3;
  }
  return 0;
}

/* setuptools' build_ext asks the linker to export PyInit_<name> on some platforms. The library is
 * loaded with ctypes, never imported; this stub only satisfies that export. */
HAPTO_API void* PyInit__kernel(void) { return NULL; }
