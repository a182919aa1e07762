/* Shared by the hydraulic kernel (_kernel.c) and the compiled teleoperation step
 * (hapto_sim/teleop/_fast_step.c, the gain schedule's friction model): the packed actuator
 * parameter layout (kernel.PARAM_NAMES) and the stick-slip bristle of
 * hapto_sim/hydraulics/friction.py (stribeck_curve, bristle_step), in the Python reference's
 * operation order (compile with -ffp-contract=off). */
#ifndef HAPTO_KERNEL_PARAMS_H
#define HAPTO_KERNEL_PARAMS_H

#include <math.h>

/* ------------------------------------------------------------------------------ parameters
 * Packed double parameters of one actuator; kernel.py packs them in this order
 * (kernel.PARAM_NAMES). Derived quantities (flow gain, spool travel limit, pressure bounds) are
 * computed in Python, by the same properties the reference uses, so they are bitwise equal. */
enum {
  P_SPOOL_GAIN = 0,    /* k_sp [m/V] */
  P_TIME_CONSTANT,     /* tau [s] */
  P_MAX_VOLTAGE,       /* [V] */
  P_SPOOL_LIMIT,       /* spool travel limit [m] */
  P_OVERLAP,           /* [m] */
  P_FLOW_GAIN,         /* K_v = c_d sqrt(2/rho) [m^1.5/kg^0.5] */
  P_AREA_GRADIENT,     /* w [m^2/m] */
  P_SUPPLY_PRESSURE,   /* P_s [Pa] */
  P_TANK_PRESSURE,     /* P_r [Pa] */
  P_P_MIN,             /* [Pa] */
  P_P_MAX,             /* [Pa] */
  P_AREA_A,            /* A1 [m^2] or [m^3/rad] */
  P_AREA_B,            /* A2 [m^2] or [m^3/rad] */
  P_STROKE,            /* L [m] or [rad] */
  P_LINE_VOLUME_A,     /* V1 bar [m^3] */
  P_LINE_VOLUME_B,     /* V2 bar [m^3] */
  P_BULK_MODULUS,      /* beta_h [Pa] */
  P_ORIGIN,            /* actuator length at y = 0 [m] or [rad] */
  P_FRICTION_STATIC,   /* F_S [N] */
  P_FRICTION_COULOMB,  /* F_C [N] */
  P_STRIBECK_VELOCITY, /* xdot_sv [m/s] */
  P_STICK_STIFFNESS,   /* sigma0 [N/m]; 0 when frictionless */
  P_STICK_DAMPING,     /* sigma1 [N s/m] */
  P_VALVE_OMEGA,       /* omega_v [rad/s] of a second-order spool; 0 = first-order lag (3.11) */
  P_VALVE_ZETA,        /* zeta_v [-] */
  P_MIN_VOLUME_FRACTION, /* cylinder._MIN_VOLUME_FRACTION [-] */
  P_LAMINAR_PRESSURE,  /* valve.LAMINAR_PRESSURE [Pa] */
  P_COUNT
};

/* DivergenceGuard's bounds on one hydraulic actuator, b = (length min, length max, |velocity|
 * max, pressure min, pressure max) [m, m, m/s, Pa, Pa]: 1 if its state is within them. Shared by
 * the compiled loops (_fast_step.c, _rig_loop.c). */
static inline int actuator_within(const double* b, double len, double vel, double p1, double p2) {
  return b[0] <= len && len <= b[1] && -b[2] <= vel && vel <= b[2] && b[3] <= p1 && p1 <= b[4] &&
         b[3] <= p2 && p2 <= b[4];
}

static inline double stribeck_curve(double velocity, const double* p) {
  double r = velocity / p[P_STRIBECK_VELOCITY];
  return p[P_FRICTION_COULOMB] + (p[P_FRICTION_STATIC] - p[P_FRICTION_COULOMB]) * exp(-r * r);
}

/* friction.bristle_step: out = (z', F_fr'). */
static inline void bristle_step(double z, double velocity, double dt, const double* p, double* z_out,
                         double* f_out) {
  if (p[P_FRICTION_STATIC] == 0.0) {
    *z_out = 0.0;
    *f_out = 0.0;
    return;
  }
  double k = p[P_STICK_STIFFNESS];
  double z_max = stribeck_curve(velocity, p) / k;
  double z_new = z + dt * velocity;
  if (z_new > z_max) {
    *z_out = z_max;
    *f_out = k * z_max;
  } else if (z_new < -z_max) {
    *z_out = -z_max;
    *f_out = -k * z_max;
  } else {
    *z_out = z_new;
    *f_out = k * z_new + p[P_STICK_DAMPING] * velocity;
  }
}

#endif /* HAPTO_KERNEL_PARAMS_H */
