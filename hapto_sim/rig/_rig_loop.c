/* Compiled closed loop of the 1-DOF bilateral rig (hapto_sim.rig.fast_loop).
 *
 * One call runs a block of control periods of hapto_sim/rig/experiment.py::run_rig in its plain
 * configuration (no link, exact measurements), writing one record row per period:
 *
 *   hapto_sim/rig/sim.py            RigSim.state, load_force (RigConfig.load_force),
 *                                   slave_acceleration(_with), step
 *   hapto_sim/control/bilateral.py  ForceModeController.law (5.1), (5.2) and
 *                                   _DisplacementController.law (5.42)/(5.43) = (5.100)/(5.101)
 *   mj_forward, mj_step (MuJoCo's C API through pointers handed over by Python: no link against
 *   libmujoco), then the kernel's failure flag and the DivergenceGuard's checks
 *   (hapto_sim/divergence.py).
 *
 * The same math in the same operation order as the Python reference, so both give bitwise the
 * same records and states (compile with -ffp-contract=off; tests/test_rig_fast_loop.py). Any
 * change to the Python reference must be mirrored here. C99, no CPython API; loaded with ctypes.
 */

#include <math.h>
#include <stddef.h>

#include <mujoco/mjdata.h>
#include <mujoco/mjmodel.h>
#include <mujoco/mjtype.h>

#include "../hydraulics/_kernel_params.h"

#if defined(_WIN32)
#define HAPTO_API __declspec(dllexport)
#else
#define HAPTO_API __attribute__((visibility("default")))
#endif

/* Configuration doubles. */
enum {
  RC_DT = 0,        /* control period [s] */
  RC_MODE,          /* 1: force mode, 2: displacement (free, combined) */
  RC_EXACT_ACC,     /* force mode: F_m sees this step's exact acceleration (one mj_forward) */
  RC_L,             /* law constants (6): force: k_p, c_fh, c_fl, c_xm, c_xs, c_acc;
                       displacement: K_p1, K_p2, K_p3, K_p4 */
  RC_PS = RC_L + 6, /* P_s - P_r [Pa] */
  RC_K_LAW,         /* the k_s the law sees [N/m] */
  RC_K_ENV,         /* the plant's k_s [N/m] */
  RC_HAS_CONTACT,   /* 1: F_l = k_s (x_s - c)+ */
  RC_CONTACT_AT,    /* c [m] */
  RC_GUARD,         /* per hydraulic actuator: length lo, hi, speed, pressure lo, hi (4 x 5) */
  RC_COUNT = RC_GUARD + 20
};
/* Configuration ints. */
enum {
  RI_STEPS = 0,     /* physics steps per control period */
  RI_VALVE,         /* actuator ids: valve, master force, operator force */
  RI_FM,
  RI_FH,
  RI_ADR,           /* the valve's activation address */
  RI_NGUARD,        /* hydraulic actuators the guard watches (<= 4) */
  RI_GUARD_ID,      /* their ids (4) */
  RI_GUARD_ADR = RI_GUARD_ID + 4, /* their activation addresses (4) */
  RI_NWARN = RI_GUARD_ADR + 4,
  RI_WARN,          /* warning codes (8) */
  RI_COUNT = RI_WARN + 8
};
/* Record row: t, xs, xs_dot, PL, xsp, xm, xm_dot, u, Fm, Fh, Fl. */
#define ROW 11

#define RIG_DONE 0
#define RIG_DIVERGED 2  /* period *done - 1 was recorded, its physics failed a check */
#define RIG_NONFINITE 3 /* period *done was recorded with a non-finite state or command */

HAPTO_API int hapto_rig_layout(int which) {
  switch (which) {
    case 0: return RC_COUNT;
    case 1: return RI_COUNT;
    case 2: return ROW;
    default: return -1;
  }
}

typedef void (*mj_fn)(const mjModel*, mjData*);

/* hydraulics.valve.sgn */
static double sgn(double x) { return x > 0.0 ? 1.0 : (x < 0.0 ? -1.0 : 0.0); }

/* BilateralController._root */
static double root(double ps, double s, double p_load) {
  double arg = ps - s * p_load;
  return arg > 0.0 ? sqrt(arg) : 0.0;
}

/* DivergenceGuard.check without the message: 1 if a check fails. */
static int guard_fails(const int* ic, const double* c, const mjData* d) {
  for (int k = 0; k < ic[RI_NWARN]; k++) {
    if (d->warning[ic[RI_WARN + k]].number) return 1;
  }
  for (int j = 0; j < ic[RI_NGUARD]; j++) {
    int i = ic[RI_GUARD_ID + j], a = ic[RI_GUARD_ADR + j];
    const double* b = c + RC_GUARD + 5 * j;
    if (!actuator_within(b, d->actuator_length[i], d->actuator_velocity[i], d->act[a + 1],
                         d->act[a + 2]))
      return 1;
  }
  return 0;
}

/* Periods [k0, k1) of a run of n periods; fh: F_h(k dt) for all n; rec: n x ROW.
 * mj_fns: mj_step, mj_forward. *done: the next period to run (or the failing one). */
HAPTO_API int hapto_rig_run(const double* c, const int* ic, const mjModel* m, mjData* d,
                            void* const* mj_fns, const int* kernel_pending, int k0, int k1,
                            int n, const double* fh, double* rec, int* done) {
  mj_fn mj_step = (mj_fn)mj_fns[0];
  mj_fn mj_forward = (mj_fn)mj_fns[1];
  const double dt = c[RC_DT];
  const double* L = c + RC_L;
  const int a = ic[RI_ADR];
  const int force_mode = c[RC_MODE] == 1.0, exact = c[RC_EXACT_ACC] != 0.0;
  const double k_s = c[RC_K_LAW], k_env = c[RC_K_ENV], contact = c[RC_CONTACT_AT];
  const int has_contact = c[RC_HAS_CONTACT] != 0.0;
  *done = k0;
  for (int k = k0; k < k1; k++) {
    double t = k * dt;
    double xs = d->qpos[0], xs_dot = d->qvel[0], pl = d->act[a + 1] - d->act[a + 2];
    double xsp = d->act[a], xm = d->qpos[1], xm_dot = d->qvel[1];
    double f_l;
    if (!has_contact)
      f_l = k_env * xs;
    else
      f_l = xs > contact ? k_env * (xs - contact) : 0.0;
    double f_h = fh[k];
    double xs_ddot = d->qacc[0];
    double u, f_m;
    double r = root(c[RC_PS], sgn(xsp), pl);
    if (force_mode) {
      u = -L[0] * (pl - k_s * f_h * L[1]) * r;
      if (exact) { /* the law's u does not use the acceleration; F_m sees this step's */
        d->ctrl[ic[RI_VALVE]] = u;
        mj_forward(m, d);
        xs_ddot = d->qacc[0];
      }
      double fl_term = k_s > 0.0 ? L[2] * f_l / k_s : 0.0;
      f_m = fl_term - L[3] * xm_dot + L[4] * xs_dot + L[5] * xs_ddot - f_h;
    } else {
      double err = xs - xm;
      u = (-L[0] * err - L[1] * pl) * r;
      f_m = L[2] * err + L[3] * pl;
    }
    double* row = rec + (size_t)k * ROW;
    row[0] = t;
    row[1] = xs;
    row[2] = xs_dot;
    row[3] = pl;
    row[4] = xsp;
    row[5] = xm;
    row[6] = xm_dot;
    row[7] = u;
    row[8] = f_m;
    row[9] = f_h;
    row[10] = f_l;
    if (!(isfinite(xs) && isfinite(pl) && isfinite(u + f_m))) {
      *done = k;
      return RIG_NONFINITE;
    }
    if (k < n - 1) {
      for (int s = 0; s < ic[RI_STEPS]; s++) {
        d->ctrl[ic[RI_VALVE]] = u;
        d->ctrl[ic[RI_FM]] = f_m;
        d->ctrl[ic[RI_FH]] = f_h;
        mj_step(m, d);
        if ((kernel_pending != NULL && *kernel_pending) || guard_fails(ic, c, d)) {
          *done = k + 1;
          return RIG_DIVERGED;
        }
      }
    }
    *done = k + 1;
  }
  return RIG_DONE;
}

/* setuptools' build_ext asks the linker to export PyInit_<name> on some platforms. The library is
 * loaded with ctypes, never imported; this stub only satisfies that export. */
HAPTO_API void* PyInit__rig_loop(void) { return NULL; }
