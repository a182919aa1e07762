/* Compiled whole-step fast path of the 1 kHz teleoperation loop (hapto_sim.teleop.fast_step).
 *
 * One call runs up to n control periods of TeleopLoop.step (hapto_sim/teleop/loop.py) in the
 * loop's plain configuration, and writes one record row per period into a preallocated array:
 *
 *   hapto_sim/master/device.py        HapticDevice.saturate, HapticDevice.step      (3.1)
 *   hapto_sim/virtual_fixtures/        FixtureSet.force_at with its broad phase; impedance
 *                                     GuidanceFixture (line, circle, polyline) and
 *                                     ForbiddenRegionFixture (sphere, capsule, box), Fig. 4.2
 *   hapto_sim/master/mapping.py       WorkspaceMapping.to_slave (clutch engaged)
 *   hapto_sim/teleop/loop.py          the command speed limit
 *   hapto_sim/kinematics/ik.py        StickIK._closed_form (Section 3.1)
 *   hapto_sim/control/npi.py, pi.py   NPIController.update, antiwindup_update
 *   mj_step (the MuJoCo C API, called through a pointer handed over by Python, so this library
 *   needs no link against libmujoco), then the kernel's failure flag and the
 *   DivergenceGuard's checks (hapto_sim/divergence.py).
 *   hapto_sim/control/gain_schedule.py  PayloadGainSchedule.observe / apply, with
 *   hapto_sim/control/tool_force.py     ToolForceEstimator.static_force, gravity_torque,
 *                                     friction (mj_jacSite, mj_jacSubtreeCom through pointers)
 *
 * The same math in the same operation order as the Python reference, so both paths give
 * bitwise identical trajectories (compile with -ffp-contract=off, never -ffast-math;
 * tests/test_fast_step.py compares them step by step on real tasks). Any change to the Python
 * reference must be mirrored here.
 *
 * Fixtures ramping in after a phase change (TeleopConfig.fixture_ramp_time) are weighted and
 * offset as TeleopLoop.fixture_weights / FixtureSet.evaluate do.
 *
 * Everything the period needs that this file does not do (a rising button edge, the clutch,
 * an IK target the closed form declines, a non-finite input) ends the call *before* the period
 * changes any state: Python then runs that period itself and calls again. The layouts of the
 * packed arrays are the enums below; fast_step.py packs them in the same order. The entry point
 * is hapto_fast_call (one pointer block, the A_* enum, and a period range): it also makes the
 * island-sleep record's resume test and record (hapto_sim/island_sleep.py) and checks that the
 * hydraulic callback mj_step will call is the compiled kernel's.
 * C99, no CPython API; loaded with ctypes. Not thread-safe (neither is the Python path).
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

/* ------------------------------------------------------------------------------ layouts */
/* Doubles of the configuration. */
enum {
  C_DT = 0,                 /* control period = device step [s] */
  C_DEV_P00, C_DEV_P01, C_DEV_P10, C_DEV_P11, /* exp(A dt) of (3.1) */
  C_DEV_K,                  /* k_h [N/m] */
  C_DEV_LO = C_DEV_K + 1,   /* workspace lower corner (3) */
  C_DEV_HI = C_DEV_LO + 3,  /* upper corner (3) */
  C_DEV_PEAK = C_DEV_HI + 3,
  C_DEV_CONT,
  C_DEV_CONT2,              /* continuous_force ** 2 */
  C_DEV_PEAKDUR,
  C_DEV_HEATCAP,
  C_MAP_SRT,                /* (scale R)^T, row-major (9) */
  C_MAP_OFF = C_MAP_SRT + 9, /* offset (3) */
  C_MAX_STEP = C_MAP_OFF + 3, /* command step limit [m] (used if I_HAS_MAX_STEP) */
  C_FS_MAX_FORCE,           /* FixtureSet.max_force (used if I_HAS_MAX_FORCE) */
  C_IK_G,                   /* closed-form geometry (12) */
  C_IK_LO = C_IK_G + 12,    /* joint lower limits (6) */
  C_IK_HI = C_IK_LO + 6,    /* upper (6) */
  C_IK_B = C_IK_HI + 6,     /* bounds of n.x <= b (8) */
  C_ROLL = C_IK_B + 8,      /* theta6, clipped to its range */
  C_NPI = C_ROLL + 1,       /* 6 x N_NPI */
  C_GUARD = C_NPI + 6 * 11, /* 6 x 6: lo, hi, vmax, pmin, pmax, unused */
  C_RAMP_TIME = C_GUARD + 36, /* TeleopConfig.fixture_ramp_time [s] */
  C_COUNT
};
/* Per NPI controller. */
enum { N_KPL = 0, N_INV_EP, N_DKP_EP, N_KIL_DT, N_DKI_DT, N_INV_EI, N_UDB, N_TH, N_BLEED, N_BC,
       N_UMAX, N_COUNT };

/* Ints of the configuration. */
enum {
  I_PHYSICS_STEPS = 0,
  I_QADR,                    /* qpos addresses (6) */
  I_CTRL = I_QADR + 6,       /* actuator ids (6) */
  I_TIP_SID = I_CTRL + 6,
  I_NFIX,
  I_HAS_MAX_STEP,
  I_HAS_MAX_FORCE,
  I_NWARN,
  I_WARN,                    /* warning codes (8) */
  I_GUARD_ID = I_WARN + 8,   /* hydraulic actuator ids (6) */
  I_GUARD_ADR = I_GUARD_ID + 6, /* their activation addresses (6) */
  I_COUNT = I_GUARD_ADR + 6
};

/* State (read and written). */
enum {
  S_POS = 0,               /* stylus position (3) */
  S_VEL = 3,               /* stylus velocity (3) */
  S_HEAT = 6,              /* I^2 t state */
  S_DEV_TIME,              /* device time */
  S_HELD,                  /* ClutchedMapping held target (3) */
  S_COMMAND = S_HELD + 3,  /* previous slave command (3) */
  S_INTEGRAL = S_COMMAND + 3, /* NPI integrators (6) */
  S_Q_IK = S_INTEGRAL + 6, /* last IK solution (6) */
  S_BUTTON = S_Q_IK + 6,   /* stylus button state (0/1) */
  S_RAMP_ACTIVE,           /* fixtures ramping in (TeleopLoop._ramp_new is not None) */
  S_RAMP_START,            /* the ramp's start time [s] */
  S_SLEEP_TIME,            /* SleepRecord.time: d->time after the last recorded step [s] */
  S_FORCE,                 /* the force applied at the stylus in the last period (3) */
  S_SLEEP_CHANGED = S_FORCE + 3, /* 1: a call changed the sleep record's tree_asleep since
                                    Python last cleared it (fast_step.py, on every hand-over) */
  S_SCHED,                 /* a copy of the gain schedule's state, sched[G_STATE..G_SIZE), taken
                              at the end of every call (Python reads it, C never does) */
  S_COUNT = S_SCHED + 60   /* G_SIZE - G_STATE (hapto_fast_layout refuses otherwise) */
};

/* Fixtures: FIX_STRIDE doubles each. */
#define FIX_STRIDE 32
enum { F_KIND = 0, F_HAS_BOX, F_BOX, /* lo3 hi3 */ F_STIFF = F_BOX + 6, F_TOL, F_DAMP, F_FMAX,
       F_RAMP, F_GEOM, /* geometry: at most 15 doubles */
       F_NEW = 28,     /* 1 if the fixture is ramping in (TeleopLoop._ramp_new) */
       F_DELTA = 29 }; /* its ramp offset delta (3), TeleopLoop._ramp_delta */
enum { K_LINE = 1, K_CIRCLE = 2, K_POLYLINE = 3, K_SPHERE = 4, K_CAPSULE = 5, K_BOX = 6 };
/* polyline: F_GEOM = offset into the segment buffer, F_GEOM + 1 = segment count; 7 doubles per
 * segment: a (3), d (3), |d|^2. */

/* Record row (REC_WIDTH doubles; booleans as 0/1). */
enum {
  R_TIME = 0,
  R_HAND = 1,
  R_MASTER = 4,
  R_FORCE_REQ = 7,
  R_FORCE = 10,
  R_SLAVE_TARGET = 13,
  R_DESIRED = 16,
  R_TIP = 19,
  R_TIP_ERROR = 22,
  R_Q_DESIRED = 25,
  R_Q = 31,
  R_JOINT_ERROR = 37,
  R_VALVE = 43,
  R_VALVE_SAT = 49,
  R_MASTER_VEL = 55,
  R_BUTTON = 58,
  R_CLUTCH,
  R_FORCE_SATURATED,
  R_VIOLATED,
  R_ADMITTANCE,
  R_RATE_LIMITED,
  R_IK_REACHED,
  R_IK_WRIST_LIMITED,
  R_WIDTH
};

/* The payload gain schedule (PayloadGainSchedule with its ToolForceEstimator): configuration,
 * then state, all doubles (ids and counts stored exactly). */
enum {
  G_ON = 0,                   /* 1: a schedule is configured */
  G_PERIOD_STEPS,             /* GainScheduleParams.period_steps */
  G_NJ,                       /* scheduled joints (<= 6) */
  G_JOINT,                    /* their arm indices (6) */
  G_MADR = G_JOINT + 6,       /* their M_jj addresses in d->M (6) */
  G_J_REF = G_MADR + 6,       /* J_j,ref [kg m^2] (6) */
  G_R_REF = G_J_REF + 6,      /* r_j,ref (6) */
  G_NPI = G_R_REF + 6,        /* per joint: K_pL, K_pS - K_pL, e_p, K_iL, K_iS - K_iL (6 x 5) */
  G_NPI_DT = G_NPI + 30,      /* the controllers' period [s] */
  G_EXPONENT,                 /* n */
  G_MIN_SCALE,                /* s_min */
  G_MAX_PAYLOAD,              /* [kg] */
  G_NOISE_FLOOR,              /* [kg] */
  G_ATTACK,                   /* filter gains per update (rising, falling) */
  G_RELEASE,
  G_GRAV_CONST,               /* gain_schedule.GRAVITY [m/s^2] */
  G_GRAVITY,                  /* the model's gravity (3) */
  G_MASS = G_GRAVITY + 3,     /* the arm subtree's mass [kg] */
  G_ROOT,                     /* its root body */
  G_TIP,                      /* the estimator's tip site */
  G_DT_PHYS,                  /* the model's timestep [s] */
  G_DADR,                     /* arm dof addresses (6) */
  G_ACT = G_DADR + 6,         /* the hydraulic actuators' ids (6) */
  G_ACT_ADR = G_ACT + 6,      /* their activation addresses (6) */
  G_PARAMS = G_ACT_ADR + 6,   /* their kernel parameters (6 x P_COUNT) */
  G_STATE = G_PARAMS + 6 * P_COUNT,
  G_COUNT = G_STATE,          /* PayloadGainSchedule._count */
  G_PAYLOAD,                  /* m^ [kg] */
  G_MAX_SEEN,                 /* max_payload_seen [kg] */
  G_SCALES,                   /* s_j (6) */
  G_MIN_SCALES = G_SCALES + 6, /* (6) */
  G_UPDATES = G_MIN_SCALES + 6, /* updates run here (Python copies the state back on change) */
  G_HAS_TF,                   /* ToolForceEstimator._t_friction is not None */
  G_T_FRICTION,
  G_BRISTLE,                  /* the estimator's bristles (6) */
  G_F_FR = G_BRISTLE + 6,     /* its friction forces (6) */
  G_LEN_PREV = G_F_FR + 6,    /* actuator lengths at its last friction call (6) */
  G_GAINS = G_LEN_PREV + 6,   /* per scheduled joint the NPI constants its update wrote into
                                 the configuration: K_pL, (K_pS - K_pL) e_p, K_iL dt,
                                 (K_iS - K_iL) dt (6 x 4; read by Python, never by C) */
  G_SIZE = G_GAINS + 24
};

/* Return codes (hapto_fast_call returns 8 * periods done + code). */
#define FAST_DONE 0        /* all n periods done */
#define FAST_NEED_PYTHON 1 /* period *done is for Python; nothing of it has happened */
#define FAST_DIVERGED 2    /* period *done was stepped but failed a check (not recorded) */
#define FAST_NEED_RESUME 3 /* nothing done: MuJoCo's state was set back to the sleep record's
                              time with every tree awake (SleepRecord.resume, then call again) */
#define FAST_NOT_READY 4   /* nothing done: the hydraulic callback that this library's mj_step
                              calls is not the compiled kernel's (Python steps instead) */

/* The pointers of hapto_fast_call's first argument (fast_step.py packs them, the inputs' when
 * they change): the packed arrays, MuJoCo's model, data and functions, the kernel's failure
 * flag, the sleep record's tree_asleep (NULL if the model does not sleep), the address of
 * mjcb_act_dyn in the library of mj_step and the kernel callback it must hold, and the inputs
 * and record rows (hands n x 3, buttons, clutch n, rows n x R_WIDTH; a call runs rows
 * start..stop-1 of them). */
enum { A_CFG = 0, A_ICFG, A_FIX, A_SEGS, A_STATE, A_SCHED, A_MODEL, A_DATA, A_MJ_FNS,
       A_PENDING, A_SLEEP, A_MJCB, A_KERNEL_CB, A_HANDS, A_BUTTONS, A_CLUTCH, A_ROWS, A_COUNT };

/* Layout version: bumped whenever the meaning of an array or an argument changes. */
#define FAST_LAYOUT_VERSION 5

HAPTO_API int hapto_fast_layout(int which) {
  switch (which) {
    case 0: return C_COUNT;
    case 1: return I_COUNT;
    case 2: return S_COUNT;
    case 3: return FIX_STRIDE;
    case 4: return R_WIDTH;
    case 5: return N_COUNT;
    case 6: return G_STATE;
    case 7: return G_SIZE;
    case 8: return P_COUNT;
    case 9: return FAST_LAYOUT_VERSION;
    case 10: return A_COUNT;
    case 11: return S_COUNT - S_SCHED == G_SIZE - G_STATE; /* the schedule's copy fits */
    default: return -1;
  }
}

typedef void (*mj_step_fn)(const mjModel*, mjData*);
typedef void (*mj_jac_site_fn)(const mjModel*, const mjData*, mjtNum*, mjtNum*, int);
typedef void (*mj_jac_subtree_fn)(const mjModel*, mjData*, mjtNum*, int);

/* ------------------------------------------------------------------------------ fixtures */
static double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

/* SpringParams.magnitude */
static double spring_magnitude(const double* f, double deviation, double rate) {
  double excess = deviation - f[F_TOL];
  if (excess <= 0.0) return 0.0;
  double ramp = excess / f[F_RAMP];
  double mag = f[F_STIFF] * excess + f[F_DAMP] * rate * (ramp < 1.0 ? ramp : 1.0);
  if (mag <= 0.0) return 0.0;
  return mag < f[F_FMAX] ? mag : f[F_FMAX];
}

/* Closest path point (LinePath / CirclePath / PolylinePath.closest, the point only). */
static void path_closest(const double* f, const double* segs, const double* p, double* out) {
  const double* g = f + F_GEOM;
  int kind = (int)f[F_KIND];
  if (kind == K_LINE) { /* start, d, d_over_l2 */
    double w[3] = {p[0] - g[0], p[1] - g[1], p[2] - g[2]};
    double t = dot3(w, g + 6);
    t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
    for (int i = 0; i < 3; i++) out[i] = g[i] + t * g[3 + i];
  } else if (kind == K_CIRCLE) { /* centre, e0, e1, radius */
    double w[3] = {p[0] - g[0], p[1] - g[1], p[2] - g[2]};
    double a = dot3(w, g + 3);
    double b = dot3(w, g + 6);
    double rho = sqrt(a * a + b * b);
    if (rho < 1e-15) {
      a = 1.0;
      b = 0.0;
      rho = 1.0;
    }
    double k = g[9] / rho;
    double ka = k * a, kb = k * b;
    for (int i = 0; i < 3; i++) out[i] = g[i] + ka * g[3 + i] + kb * g[6 + i];
  } else { /* K_POLYLINE */
    int off = (int)g[0], m = (int)g[1];
    double best = 0.0;
    for (int s = 0; s < m; s++) {
      const double* sg = segs + (size_t)(off + 7 * s);
      double w[3] = {p[0] - sg[0], p[1] - sg[1], p[2] - sg[2]};
      double t = dot3(w, sg + 3) / sg[6];
      t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
      double q[3], r[3];
      for (int i = 0; i < 3; i++) {
        q[i] = sg[i] + t * sg[3 + i];
        r[i] = p[i] - q[i];
      }
      double r2 = dot3(r, r);
      if (s == 0 || r2 < best) { /* np.argmin: the first of equal minima */
        best = r2;
        out[0] = q[0];
        out[1] = q[1];
        out[2] = q[2];
      }
    }
  }
}

/* Region.surface (signed distance phi and outward normal; the surface point is not needed). */
static void region_surface(const double* f, const double* p, double* phi, double* n) {
  const double* g = f + F_GEOM;
  int kind = (int)f[F_KIND];
  if (kind == K_SPHERE) { /* centre, radius */
    double w[3] = {p[0] - g[0], p[1] - g[1], p[2] - g[2]};
    double rho = sqrt(dot3(w, w));
    if (rho < 1e-15) {
      n[0] = 0.0;
      n[1] = 0.0;
      n[2] = 1.0;
    } else {
      for (int i = 0; i < 3; i++) n[i] = w[i] / rho;
    }
    *phi = rho - g[3];
  } else if (kind == K_CAPSULE) { /* start, d, d_over_l2, perp, radius */
    double w[3] = {p[0] - g[0], p[1] - g[1], p[2] - g[2]};
    double t = dot3(w, g + 6);
    t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
    double r[3];
    for (int i = 0; i < 3; i++) r[i] = p[i] - (g[i] + t * g[3 + i]);
    double rho = sqrt(dot3(r, r));
    if (rho < 1e-15) {
      for (int i = 0; i < 3; i++) n[i] = g[9 + i];
    } else {
      for (int i = 0; i < 3; i++) n[i] = r[i] / rho;
    }
    *phi = rho - g[12];
  } else { /* K_BOX: centre, half extents, rotation (row-major, world <- box) */
    const double* h = g + 3;
    const double* rot = g + 6;
    double w[3] = {p[0] - g[0], p[1] - g[1], p[2] - g[2]};
    double q[3], ex[3];
    int outside = 0;
    for (int j = 0; j < 3; j++) { /* q = w @ rot */
      q[j] = w[0] * rot[j] + w[1] * rot[3 + j] + w[2] * rot[6 + j];
      ex[j] = fabs(q[j]) - h[j];
      if (ex[j] > 0.0) outside = 1;
    }
    if (outside) { /* phi > 0: a point outside gets no force; the normal is not used */
      double s[3], d[3];
      for (int j = 0; j < 3; j++) {
        s[j] = q[j] < -h[j] ? -h[j] : (q[j] > h[j] ? h[j] : q[j]);
        d[j] = q[j] - s[j];
      }
      *phi = sqrt(dot3(d, d));
      n[0] = n[1] = n[2] = 0.0;
    } else {
      int i = 0;
      for (int j = 1; j < 3; j++) {
        if (ex[j] > ex[i]) i = j; /* np.argmax: the first of equal maxima */
      }
      double sign = q[i] >= 0.0 ? 1.0 : -1.0;
      *phi = ex[i];
      for (int j = 0; j < 3; j++) n[j] = rot[3 * j + i] * sign; /* rot @ (sign e_i) */
    }
  }
}

/* FixtureSet.force_at for impedance fixtures: total force (saturated) and the violation flag.
 * ramping: FixtureSet.evaluate with the weights and offsets of TeleopLoop.fixture_weights for the
 * smoothstep value w (a point outside a region's box gets nothing from it there too, so the broad
 * phase stays exact). */
static int fixtures_force(const double* fix, int nfix, const double* segs, int has_max,
                          double max_force, const double* point, const double* v, int ramping,
                          double w, double* force) {
  double fx = 0.0, fy = 0.0, fz = 0.0;
  int violated = 0;
  for (int k = 0; k < nfix; k++) {
    const double* f = fix + (size_t)k * FIX_STRIDE;
    double weight = 1.0, a[3] = {point[0], point[1], point[2]};
    if (ramping) {
      weight = 1.0 - f[F_NEW] * (1.0 - w);
      for (int i = 0; i < 3; i++) a[i] = point[i] + (1.0 - weight) * f[F_DELTA + i];
    }
    double x = a[0], y = a[1], z = a[2];
    if (f[F_HAS_BOX] != 0.0) {
      const double* b = f + F_BOX;
      if (!(b[0] <= x && x <= b[3] && b[1] <= y && y <= b[4] && b[2] <= z && z <= b[5])) continue;
    }
    int kind = (int)f[F_KIND];
    double g0 = 0.0, g1 = 0.0, g2 = 0.0;
    if (kind <= K_POLYLINE) { /* GuidanceFixture.evaluate */
      double target[3] = {0.0, 0.0, 0.0};
      path_closest(f, segs, a, target);
      double delta[3] = {target[0] - x, target[1] - y, target[2] - z};
      double d = sqrt(dot3(delta, delta));
      if (d - f[F_TOL] > 0.0) {
        violated = 1;
        double inward[3] = {delta[0] / d, delta[1] / d, delta[2] / d};
        double rate = -dot3(inward, v);
        double mag = spring_magnitude(f, d, rate);
        g0 = mag * inward[0];
        g1 = mag * inward[1];
        g2 = mag * inward[2];
      }
    } else { /* ForbiddenRegionFixture.evaluate */
      double phi, n[3];
      region_surface(f, a, &phi, n);
      double depth = -phi;
      if (depth - f[F_TOL] > 0.0) {
        violated = 1;
        double rate = -dot3(n, v);
        double mag = spring_magnitude(f, depth, rate);
        g0 = mag * n[0];
        g1 = mag * n[1];
        g2 = mag * n[2];
      }
    }
    if (ramping) {
      g0 = weight * g0;
      g1 = weight * g1;
      g2 = weight * g2;
    }
    fx = fx + g0;
    fy = fy + g1;
    fz = fz + g2;
  }
  if (has_max) {
    double mag = sqrt(fx * fx + fy * fy + fz * fz);
    if (mag > max_force) {
      double k = max_force / mag;
      fx = k * fx;
      fy = k * fy;
      fz = k * fz;
    }
  }
  force[0] = fx;
  force[1] = fy;
  force[2] = fz;
  return violated;
}

/* ------------------------------------------------------------------------------ IK */
/* The roll's terms of StickIK._closed_form, the same every period of a call (roll r fixed). */
typedef struct {
  double cr, sr; /* cos r, sin r */
  double d;      /* ky + ey cr - ez sr */
} ik_roll;

static ik_roll ik_roll_terms(const double* c, double r) {
  const double* g = c + C_IK_G;
  ik_roll k;
  k.cr = cos(r);
  k.sr = sin(r);
  k.d = g[4] + g[6] * k.cr - g[7] * k.sr;
  return k;
}

/* StickIK._closed_form: 1 and q[0..2] if inside every limit, else 0. */
static int ik_closed_form(const double* c, double tx, double ty, double tz, const ik_roll* roll,
                          double* q) {
  const double* g = c + C_IK_G;
  double p1x = g[0], p1y = g[1], p1z = g[2], kx = g[3], kz = g[5], ey = g[6];
  double ez = g[7], big_a = g[8], big_b = g[9], al_a = g[10], al_b = g[11];
  double cr = roll->cr, sr = roll->sr, d = roll->d;
  double vx = tx - p1x, vy = ty - p1y;
  double rho2 = vx * vx + vy * vy - d * d;
  if (rho2 <= 0.0) return 0;
  double ux = sqrt(rho2);
  double q1 = atan2(vy, vx) - atan2(d, ux);
  double wx = ux - kx;
  double wz = tz - p1z - kz - ey * sr - ez * cr;
  double cg = (wx * wx + wz * wz - big_a * big_a - big_b * big_b) / (2.0 * big_a * big_b);
  if (!(-1.0 < cg && cg < 1.0)) return 0;
  double gamma = -acos(cg);
  double q2 = atan2(wz, wx) - atan2(big_b * sin(gamma), big_a + big_b * cg) - al_a;
  double q3 = gamma + al_a - al_b;
  const double pi = 3.141592653589793;
  if (q2 > pi) {
    q2 -= 2.0 * pi;
  } else if (q2 <= -pi) {
    q2 += 2.0 * pi;
  }
  const double* lo = c + C_IK_LO;
  const double* hi = c + C_IK_HI;
  const double* b = c + C_IK_B;
  double sum23 = q2 + q3;
  if (lo[0] < q1 && q1 < hi[0] && lo[1] < q2 && q2 < hi[1] && lo[2] < q3 && q3 < hi[2] &&
      -b[7] < sum23 && sum23 < b[6]) {
    q[0] = q1;
    q[1] = q2;
    q[2] = q3;
    return 1;
  }
  return 0;
}

/* ------------------------------------------------------------------------------ NPI */
static double antiwindup_update(double integral, double increment, double unsaturated,
                                double voltage, double backcalc_rate, double max_voltage) {
  if (voltage != unsaturated) {
    double excess = unsaturated - voltage;
    if (increment * excess <= 0.0) integral += increment;
    if (integral * excess > 0.0) {
      double bleed = backcalc_rate * excess;
      integral = fabs(bleed) < fabs(integral) ? integral - bleed : 0.0;
    }
  } else {
    integral += increment;
  }
  if (integral > max_voltage) return max_voltage;
  if (integral < -max_voltage) return -max_voltage;
  return integral;
}

/* NPIController.update: returns u, sets *sat and the integrator. */
static double npi_update(const double* g, double* integral_state, double setpoint,
                         double measured, int* sat) {
  double e = setpoint - measured;
  double v = g[N_KPL] * e + g[N_DKP_EP] * tanh(e * g[N_INV_EP]);
  if (g[N_UDB] != 0.0) {
    double th = g[N_TH];
    double s = (fabs(e) - th) / th;
    if (s > 0.0) {
      s = s >= 1.0 ? 1.0 : s * s * (3.0 - 2.0 * s);
      v += e > 0.0 ? g[N_UDB] * s : -g[N_UDB] * s;
    }
  }
  double integral = *integral_state;
  if (integral * e < 0.0) integral *= g[N_BLEED];
  v += integral;
  double umax = g[N_UMAX];
  double u = v > umax ? umax : (v < -umax ? -umax : v);
  double x = e * g[N_INV_EI];
  double increment = (g[N_KIL_DT] + g[N_DKI_DT] * exp(-x * x)) * e;
  *integral_state = antiwindup_update(integral, increment, v, u, g[N_BC], umax);
  *sat = u != v;
  return u;
}

/* ------------------------------------------------------------------------------ guard */
/* DivergenceGuard.check without the message: 1 if a check fails. */
static int guard_fails(const int* ic, const double* c, const mjData* d) {
  for (int k = 0; k < ic[I_NWARN]; k++) {
    if (d->warning[ic[I_WARN + k]].number) return 1;
  }
  for (int j = 0; j < 6; j++) {
    int i = ic[I_GUARD_ID + j], a = ic[I_GUARD_ADR + j];
    const double* b = c + C_GUARD + 6 * j;
    if (!actuator_within(b, d->actuator_length[i], d->actuator_velocity[i], d->act[a + 1],
                         d->act[a + 2]))
      return 1;
  }
  return 0;
}

/* ------------------------------------------------------------------------------ gain schedule */
/* ToolForceEstimator.friction: the estimator's bristles stepped at the schedule's rate. */
static void schedule_friction(double* g, const mjData* d, double* f_fr) {
  double t = d->time;
  if (!(g[G_HAS_TF] != 0.0 && t == g[G_T_FRICTION])) {
    double dt, vel[6];
    if (g[G_HAS_TF] == 0.0 || fabs(t - g[G_T_FRICTION] - g[G_DT_PHYS]) < 1e-12) {
      dt = g[G_DT_PHYS];
      for (int i = 0; i < 6; i++) vel[i] = d->actuator_velocity[(int)g[G_ACT + i]];
    } else {
      dt = t - g[G_T_FRICTION];
      for (int i = 0; i < 6; i++)
        vel[i] = (d->actuator_length[(int)g[G_ACT + i]] - g[G_LEN_PREV + i]) / dt;
    }
    g[G_T_FRICTION] = t;
    g[G_HAS_TF] = 1.0;
    for (int i = 0; i < 6; i++) g[G_LEN_PREV + i] = d->actuator_length[(int)g[G_ACT + i]];
    for (int i = 0; i < 6; i++) {
      double z, f;
      bristle_step(g[G_BRISTLE + i], vel[i], dt, g + G_PARAMS + P_COUNT * i, &z, &f);
      g[G_BRISTLE + i] = z;
      g[G_F_FR + i] = f;
    }
  }
  for (int i = 0; i < 6; i++) f_fr[i] = g[G_F_FR + i];
}

/* gain_schedule.gain_factor */
static double gain_factor(double j_ref, double j, double arm, double exponent, double min_scale) {
  double a = arm < 1.0 ? arm : 1.0;
  double v = a * a * pow(j_ref / j, exponent);
  return v < min_scale ? min_scale : (v > 1.0 ? 1.0 : v);
}

/* PayloadGainSchedule.observe's update and apply, into the NPI constants of c. */
static void schedule_update(double* g, double* c, const mjModel* m, mjData* d,
                            mj_jac_site_fn jac_site, mj_jac_subtree_fn jac_subtree) {
  const int nv = m->nv;
  double buf[3 * nv];
  int dadr[6];
  for (int j = 0; j < 6; j++) dadr[j] = (int)g[G_DADR + j];
  /* ToolForceEstimator.gravity_torque */
  jac_subtree(m, d, buf, (int)g[G_ROOT]);
  double gx = g[G_GRAVITY], gy = g[G_GRAVITY + 1], gz = g[G_GRAVITY + 2], mass = g[G_MASS];
  double tau_g[6];
  for (int j = 0; j < 6; j++)
    tau_g[j] = -(mass * (gx * buf[dadr[j]] + gy * buf[nv + dadr[j]] + gz * buf[2 * nv + dadr[j]]));
  /* f_hyd - f_fr */
  double f_fr[6], forces[6];
  schedule_friction(g, d, f_fr);
  for (int i = 0; i < 6; i++) {
    const double* p = g + G_PARAMS + P_COUNT * i;
    int a = (int)g[G_ACT_ADR + i];
    forces[i] = (p[P_AREA_A] * d->act[a + 1] - p[P_AREA_B] * d->act[a + 2]) - f_fr[i];
  }
  /* ToolForceEstimator.actuator_moments: actuator x arm joint, from the sparse rows */
  double mom[6][6];
  for (int i = 0; i < 6; i++) {
    for (int j = 0; j < 6; j++) mom[i][j] = 0.0;
    int a = (int)g[G_ACT + i];
    int adr = d->moment_rowadr[a], nnz = d->moment_rownnz[a];
    for (int k = adr; k < adr + nnz; k++) {
      for (int j = 0; j < 6; j++) {
        if (d->moment_colind[k] == dadr[j]) mom[i][j] = d->actuator_moment[k];
      }
    }
  }
  /* ToolForceEstimator.tip_jacobian */
  jac_site(m, d, buf, NULL, (int)g[G_TIP]);
  double jac[3][6];
  for (int r = 0; r < 3; r++)
    for (int j = 0; j < 6; j++) jac[r][j] = buf[r * nv + dadr[j]];
  /* ToolForceEstimator.static_force: tau_ext, J J^T, J tau_ext, Cramer's rule for F_z */
  double tau[6];
  for (int j = 0; j < 6; j++) {
    double s = 0.0;
    for (int i = 0; i < 6; i++) s += mom[i][j] * forces[i];
    tau[j] = tau_g[j] - s;
  }
  double A[3][3], b[3];
  for (int r = 0; r < 3; r++) {
    for (int cc = 0; cc < 3; cc++) {
      double s = 0.0;
      for (int j = 0; j < 6; j++) s += jac[r][j] * jac[cc][j];
      A[r][cc] = s;
    }
    double s = 0.0;
    for (int j = 0; j < 6; j++) s += jac[r][j] * tau[j];
    b[r] = s;
  }
  double det = A[0][0] * (A[1][1] * A[2][2] - A[1][2] * A[2][1]) -
               A[0][1] * (A[1][0] * A[2][2] - A[1][2] * A[2][0]) +
               A[0][2] * (A[1][0] * A[2][1] - A[1][1] * A[2][0]);
  double zn = A[0][0] * (A[1][1] * b[2] - b[1] * A[2][1]) -
              A[0][1] * (A[1][0] * b[2] - b[1] * A[2][0]) +
              b[0] * (A[1][0] * A[2][1] - A[1][1] * A[2][0]);
  double force_z = zn / det;
  /* the payload estimate */
  double raw = -force_z / g[G_GRAV_CONST] - g[G_NOISE_FLOOR];
  raw = raw < 0.0 ? 0.0 : raw;
  raw = g[G_MAX_PAYLOAD] < raw ? g[G_MAX_PAYLOAD] : raw;
  double payload = g[G_PAYLOAD];
  double alpha = raw > payload ? g[G_ATTACK] : g[G_RELEASE];
  payload = payload + alpha * (raw - payload);
  g[G_PAYLOAD] = payload;
  if (payload > g[G_MAX_SEEN]) g[G_MAX_SEEN] = payload;
  /* apply: s_j, then NPIController.set_scale */
  const double dt = g[G_NPI_DT];
  for (int k = 0; k < (int)g[G_NJ]; k++) {
    int j = (int)g[G_JOINT + k];
    double jx = jac[0][j], jy = jac[1][j], jz = jac[2][j];
    double inertia = d->M[(int)g[G_MADR + k]] + payload * (jx * jx + jy * jy + jz * jz);
    double arm = fabs(mom[j][j]) / g[G_R_REF + k];
    double s = gain_factor(g[G_J_REF + k], inertia, arm, g[G_EXPONENT], g[G_MIN_SCALE]);
    g[G_SCALES + k] = s;
    if (s < g[G_MIN_SCALES + k]) g[G_MIN_SCALES + k] = s;
    const double* base = g + G_NPI + 5 * k;
    double* npi = c + C_NPI + N_COUNT * j;
    npi[N_KPL] = s * base[0];
    npi[N_DKP_EP] = s * base[1] * base[2];
    npi[N_KIL_DT] = s * base[3] * dt;
    npi[N_DKI_DT] = s * base[4] * dt;
    double* out = g + G_GAINS + 4 * k;
    out[0] = npi[N_KPL];
    out[1] = npi[N_DKP_EP];
    out[2] = npi[N_KIL_DT];
    out[3] = npi[N_DKI_DT];
  }
  g[G_UPDATES] += 1.0;
}

/* ------------------------------------------------------------------------------ the loop */
/* Run up to n control periods (module comment). hands: n x 3, buttons/clutch: n (0/1),
 * rec: n x R_WIDTH. *done: periods completed and recorded. */
static int run_periods(double* c, const int* ic, const double* fix, const double* segs,
                       double* st, double* sched, const mjModel* m, mjData* d,
                       void* const* mj_fns, const int* kernel_pending, int n,
                       const double* hands, const double* buttons, const double* clutch,
                       double* rec, int* done) {
  /* mj_fns: mj_step, mj_jacSite, mj_jacSubtreeCom */
  mj_step_fn mj_step = (mj_step_fn)mj_fns[0];
  mj_jac_site_fn jac_site = (mj_jac_site_fn)mj_fns[1];
  mj_jac_subtree_fn jac_subtree = (mj_jac_subtree_fn)mj_fns[2];
  const int nfix = ic[I_NFIX];
  const double dt = c[C_DT];
  const double p00 = c[C_DEV_P00], p01 = c[C_DEV_P01], p10 = c[C_DEV_P10], p11 = c[C_DEV_P11];
  const double k_h = c[C_DEV_K];
  const double* lower = c + C_DEV_LO;
  const double* upper = c + C_DEV_HI;
  const double* srt = c + C_MAP_SRT;
  const double* off = c + C_MAP_OFF;
  const double r = c[C_ROLL];
  const ik_roll roll = ik_roll_terms(c, r);
  *done = 0;
  for (int k = 0; k < n; k++) {
    const double* hand = hands + 3 * (size_t)k;
    double hx = hand[0], hy = hand[1], hz = hand[2];
    int button = buttons[k] != 0.0, clutch_pressed = clutch[k] != 0.0;
    if (!isfinite(hx + hy + hz) || clutch_pressed || (button && st[S_BUTTON] == 0.0))
      return FAST_NEED_PYTHON;
    double t = d->time;
    /* Fixture force at the stylus (Fig. 4.2). */
    const double* pos = st + S_POS;
    const double* vel = st + S_VEL;
    /* TeleopLoop.fixture_weights: the ramp ends (for good) once s >= 1. */
    int ramping = 0, ramp_over = 0;
    double w = 1.0;
    if (st[S_RAMP_ACTIVE] != 0.0) {
      double s = (t - st[S_RAMP_START]) / c[C_RAMP_TIME];
      if (s >= 1.0) {
        ramp_over = 1;
      } else {
        ramping = 1;
        s = 0.0 > s ? 0.0 : s;
        w = s * s * (3.0 - 2.0 * s);
      }
    }
    double f_req[3] = {0.0, 0.0, 0.0};
    int violated = 0;
    if (nfix > 0)
      violated = fixtures_force(fix, nfix, segs, ic[I_HAS_MAX_FORCE], c[C_FS_MAX_FORCE], pos,
                                vel, ramping, w, f_req);
    /* HapticDevice.step: saturate, then the exact ZOH step of (3.1) with the workspace clamp. */
    double fx = f_req[0], fy = f_req[1], fz = f_req[2];
    double mag2 = fx * fx + fy * fy + fz * fz;
    if (!isfinite(mag2)) return FAST_NEED_PYTHON;
    double heat = st[S_HEAT];
    double limit =
        (c[C_DEV_PEAKDUR] <= 0.0 || heat >= c[C_DEV_HEATCAP]) ? c[C_DEV_CONT] : c[C_DEV_PEAK];
    if (mag2 > limit * limit) {
      double s = limit / sqrt(mag2);
      fx *= s;
      fy *= s;
      fz *= s;
    }
    double f_app[3] = {fx, fy, fz};
    double x_eq[3] = {hx + fx / k_h, hy + fy / k_h, hz + fz / k_h};
    double new_x[3], new_v[3];
    for (int i = 0; i < 3; i++) {
      double e = pos[i] - x_eq[i];
      double v = vel[i];
      double x = x_eq[i] + p00 * e + p01 * v;
      v = p10 * e + p11 * v;
      if (x < lower[i]) {
        x = lower[i];
        v = v > 0.0 ? v : 0.0;
      } else if (x > upper[i]) {
        x = upper[i];
        v = v < 0.0 ? v : 0.0;
      }
      new_x[i] = x;
      new_v[i] = v;
    }
    double new_heat = heat + (fx * fx + fy * fy + fz * fz - c[C_DEV_CONT2]) * dt;
    new_heat = new_heat > 0.0 ? new_heat : 0.0;
    int saturated = 0;
    if (violated) {
      double ap = f_app[0] * f_app[0] + f_app[1] * f_app[1] + f_app[2] * f_app[2];
      double rq = f_req[0] * f_req[0] + f_req[1] * f_req[1] + f_req[2] * f_req[2];
      saturated = ap < rq - 1e-12;
    }
    /* Mapping (clutch engaged): p @ (s R)^T + o. */
    double target[3];
    for (int j = 0; j < 3; j++)
      target[j] = (new_x[0] * srt[j] + new_x[1] * srt[3 + j] + new_x[2] * srt[6 + j]) + off[j];
    /* Command speed limit. */
    double command[3] = {target[0], target[1], target[2]};
    int rate_limited = 0;
    if (ic[I_HAS_MAX_STEP]) {
      const double* cm = st + S_COMMAND;
      double dx = target[0] - cm[0], dy = target[1] - cm[1], dz = target[2] - cm[2];
      double dist = sqrt(dx * dx + dy * dy + dz * dz);
      double step_max = c[C_MAX_STEP];
      if (dist > step_max) {
        double kk = step_max / dist;
        command[0] = cm[0] + kk * dx;
        command[1] = cm[1] + kk * dy;
        command[2] = cm[2] + kk * dz;
        rate_limited = 1;
      }
    }
    /* IK, closed form only (Newton is Python's). */
    double x3[3];
    if (!ik_closed_form(c, command[0], command[1], command[2], &roll, x3)) return FAST_NEED_PYTHON;
    /* -- from here on the period is committed -- */
    double q_d[6] = {x3[0], x3[1], x3[2], -(x3[1] + x3[2]), 0.0, r};
    const double* b = c + C_IK_B;
    double s23 = x3[1] + x3[2];
    double slack6 = b[6] - s23, slack7 = b[7] + s23;
    int wrist_limited = (slack6 < slack7 ? slack6 : slack7) <= 1e-9;
    for (int i = 0; i < 3; i++) {
      st[S_POS + i] = new_x[i];
      st[S_VEL + i] = new_v[i];
      st[S_HELD + i] = target[i];
      st[S_COMMAND + i] = command[i];
    }
    st[S_HEAT] = new_heat;
    st[S_DEV_TIME] += dt;
    for (int i = 0; i < 3; i++) st[S_FORCE + i] = f_app[i];
    st[S_BUTTON] = button;
    if (ramp_over) st[S_RAMP_ACTIVE] = 0.0;
    for (int j = 0; j < 6; j++) st[S_Q_IK + j] = q_d[j];
    /* NPI per joint on the measured angles. */
    double q[6], volts[6];
    int sats[6];
    for (int j = 0; j < 6; j++) q[j] = d->qpos[ic[I_QADR + j]];
    for (int j = 0; j < 6; j++) {
      volts[j] = npi_update(c + C_NPI + N_COUNT * j, st + S_INTEGRAL + j, q_d[j], q[j], &sats[j]);
      d->ctrl[ic[I_CTRL + j]] = volts[j];
    }
    /* Hydraulics: one control period of MuJoCo steps, then the checks. */
    for (int s = 0; s < ic[I_PHYSICS_STEPS]; s++) mj_step(m, d);
    if ((kernel_pending != NULL && *kernel_pending) || guard_fails(ic, c, d)) {
      *done = k;
      return FAST_DIVERGED;
    }
    const double* tip = d->site_xpos + 3 * (size_t)ic[I_TIP_SID];
    double* row = rec + (size_t)k * R_WIDTH;
    row[R_TIME] = t;
    for (int i = 0; i < 3; i++) {
      row[R_HAND + i] = hand[i];
      row[R_MASTER + i] = new_x[i];
      row[R_FORCE_REQ + i] = f_req[i];
      row[R_FORCE + i] = f_app[i];
      row[R_SLAVE_TARGET + i] = target[i];
      row[R_DESIRED + i] = command[i];
      row[R_TIP + i] = tip[i];
      row[R_TIP_ERROR + i] = tip[i] - command[i];
      row[R_MASTER_VEL + i] = new_v[i];
    }
    for (int j = 0; j < 6; j++) {
      row[R_Q_DESIRED + j] = q_d[j];
      row[R_Q + j] = q[j];
      row[R_JOINT_ERROR + j] = q_d[j] - q[j];
      row[R_VALVE + j] = volts[j];
      row[R_VALVE_SAT + j] = sats[j];
    }
    row[R_BUTTON] = button;
    row[R_CLUTCH] = 0.0;
    row[R_FORCE_SATURATED] = saturated;
    row[R_VIOLATED] = violated;
    row[R_ADMITTANCE] = 0.0;
    row[R_RATE_LIMITED] = rate_limited;
    row[R_IK_REACHED] = 1.0;
    row[R_IK_WRIST_LIMITED] = wrist_limited;
    /* PayloadGainSchedule.observe: gains for the next period */
    if (sched[G_ON] != 0.0) {
      sched[G_COUNT] += 1.0;
      if (!(sched[G_COUNT] < sched[G_PERIOD_STEPS])) {
        sched[G_COUNT] = 0.0;
        schedule_update(sched, c, m, d, jac_site, jac_subtree);
      }
    }
    *done = k + 1;
  }
  return FAST_DONE;
}

/* MuJoCo's island sleep across a key frame (hapto_sim/island_sleep.py, SleepRecord): whether
 * d's state was set back to the recorded time while every tree is awake and the record says
 * some slept, i.e. SleepRecord.resume has to rebuild the sleeping trees before the next step. */
static int sleep_needs_resume(const mjModel* m, const mjData* d, const double* st,
                              const int* asleep) {
  if (d->time != st[S_SLEEP_TIME]) return 0;
  const int awake = -(1 + mjMINAWAKE);
  int differ = 0;
  for (int t = 0; t < m->ntree; t++) {
    if (d->tree_asleep[t] != awake) return 0;
    if (asleep[t] != awake) differ = 1;
  }
  return differ;
}

/* SleepRecord.record: d's sleep counters and time after the last step (S_SLEEP_CHANGED is set,
 * never cleared: Python may hand several calls' state over at once). */
static void sleep_record(const mjModel* m, const mjData* d, double* st, int* asleep) {
  for (int t = 0; t < m->ntree; t++) {
    if (asleep[t] != d->tree_asleep[t]) {
      asleep[t] = d->tree_asleep[t];
      st[S_SLEEP_CHANGED] = 1.0;
    }
  }
  st[S_SLEEP_TIME] = d->time;
}

/* The entry point: periods start..stop-1 (run_periods) on the arrays packed in a (the A_*
 * enum), with the sleep record's resume test before and its record after. Returns 8 * periods
 * done + return code. */
HAPTO_API int hapto_fast_call(void* const* a, int start, int stop) {
  if (*(void* const*)a[A_MJCB] != a[A_KERNEL_CB]) return FAST_NOT_READY;
  const mjModel* m = (const mjModel*)a[A_MODEL];
  mjData* d = (mjData*)a[A_DATA];
  double* st = (double*)a[A_STATE];
  double* sched = (double*)a[A_SCHED];
  int* asleep = (int*)a[A_SLEEP];
  if (asleep != NULL && sleep_needs_resume(m, d, st, asleep)) return FAST_NEED_RESUME;
  int done = 0;
  const size_t k = (size_t)start;
  int code = run_periods((double*)a[A_CFG], (const int*)a[A_ICFG], (const double*)a[A_FIX],
                         (const double*)a[A_SEGS], st, sched, m, d, (void* const*)a[A_MJ_FNS],
                         (const int*)a[A_PENDING], stop - start, (const double*)a[A_HANDS] + 3 * k,
                         (const double*)a[A_BUTTONS] + k, (const double*)a[A_CLUTCH] + k,
                         (double*)a[A_ROWS] + R_WIDTH * k, &done);
  if (asleep != NULL) sleep_record(m, d, st, asleep);
  for (int i = 0; i < G_SIZE - G_STATE; i++) st[S_SCHED + i] = sched[G_STATE + i];
  return 8 * done + code;
}

/* The measures of n record rows that only accumulate (the session's TaskRun._measure_rows, whose
 * numpy path is the reference), in period order: out[0] = the largest haptic force norm
 * sqrt((fx*fx + fy*fy) + fz*fz) [N] and out[0] before, out[1] += each norm in turn [N] (the sum
 * period by period), out[2] += the rows with any valve saturated. Not part of the step. */
HAPTO_API void hapto_record_measures(const double* rows, int n, double* out) {
  double most = out[0], sum = out[1], saturated = out[2];
  for (int k = 0; k < n; k++) {
    const double* r = rows + (size_t)R_WIDTH * (size_t)k;
    const double fx = r[R_FORCE], fy = r[R_FORCE + 1], fz = r[R_FORCE + 2];
    const double f = sqrt(fx * fx + fy * fy + fz * fz);
    if (f > most) most = f;
    sum += f;
    for (int j = 0; j < R_MASTER_VEL - R_VALVE_SAT; j++) { /* the six valves */
      if (r[R_VALVE_SAT + j] != 0.0) {
        saturated += 1.0;
        break;
      }
    }
  }
  out[0] = most;
  out[1] = sum;
  out[2] = saturated;
}

/* setuptools' build_ext asks the linker to export PyInit_<name> on some platforms. The library is
 * loaded with ctypes, never imported; this stub only satisfies that export. */
HAPTO_API void* PyInit__fast_step(void) { return NULL; }
