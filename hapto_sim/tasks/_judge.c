/* The per-block arithmetic of judging a run (hapto_sim.tasks.predicates; the engine's block step,
 * hapto_sim.session.run.TaskRun.step_block, calls it right after each 10-period block's
 * mj_steps, where every numpy call costs several microseconds on the cold caches).
 *
 * hapto_clearance_sample (clearance, one call a due sample of Clearance._observe; its Python
 * reference is Clearance._sample, the same operations in the same order on the same arrays: bit
 * for bit the same minimum, place, bounds, broad phase and poses):
 *   - clearance_moves: the geoms' centres (rows ids[i] of geom_xpos) then their bodies'
 *     orientations (nb consecutive rows of xmat) copied into the poses; per group the squared
 *     distance from the same group of the reference poses (3 numbers a centre, 9 an
 *     orientation, summed in order); the largest centre move |dc| [m] and that plus the largest
 *     arm_b * |dR_b|_F [m] (arm: a bounding radius over sqrt 2), the bound on any point's move;
 *   - the first sample, or one past the broad phase (the cap grew, a centre may have moved half
 *     its margin, a point CD_REBASE): the bounds carried to the poses now (less the moves until
 *     now), these poses the new reference, and a new broad phase (clearance_broad_phase);
 *   - else, while the near pairs' least bound less twice the largest point move stays at or
 *     beyond the cap, every pair skipped at once;
 *   - else the near pairs one by one (clearance_near_pairs): a pair whose bound less its two
 *     geoms' moves stays at or beyond the cap is skipped; else mj_geomDistance at distmax
 *     (through a pointer handed over by Python, so nothing links against libmujoco) and, for a
 *     pair at distmax, a second call at far * distmax for a better bound.
 *   The minimum so far comes in and goes out in the doubles, its place in the ints.
 *
 * hapto_tip_box (forbidden entry, ForbiddenEntry._observe_block): the smallest and the largest
 * of each of 3 consecutive columns over n rows of a row-major array (out[0..2], out[3..5]; exact:
 * comparisons only), and the last row's three (out[6..8]).
 *
 * hapto_count_beyond (valve saturation, ValveSaturation.observe_rows): how many of n rows have
 * any of m consecutive columns at |u| >= threshold.
 *
 * The Python references are the numpy and plain-float paths next to each caller
 * (tests/test_task_predicates.py compares them). C99, no CPython API; loaded with ctypes. A
 * change of any argument list bumps HAPTO_JUDGE_LAYOUT (the loader refuses another one).
 */

#include <math.h>
#include <stddef.h>

#include <mujoco/mjdata.h>
#include <mujoco/mjmodel.h>
#include <mujoco/mjtype.h>

#if defined(_WIN32)
#define HAPTO_API __declspec(dllexport)
#else
#define HAPTO_API __attribute__((visibility("default")))
#endif

#define HAPTO_JUDGE_LAYOUT 2

HAPTO_API int hapto_judge_layout(void) { return HAPTO_JUDGE_LAYOUT; }

static void clearance_moves(const double* geom_xpos, const double* xmat, const int* ids, int n,
                            int nb, const double* arm, const double* ref, double* poses,
                            double* sq, double* out) {
  double moved2 = 0.0, turn = 0.0;
  for (int i = 0; i < n; i++) {
    const double* c = geom_xpos + 3 * ids[i];
    const double* r = ref + 3 * i;
    double* p = poses + 3 * i;
    double s = 0.0;
    for (int k = 0; k < 3; k++) {
      double d = c[k] - r[k];
      p[k] = c[k];
      s += d * d;
    }
    sq[i] = s;
    if (s > moved2) moved2 = s;
  }
  for (int b = 0; b < nb; b++) {
    const double* m = xmat + 9 * b;
    const double* r = ref + 3 * n + 9 * b;
    double* p = poses + 3 * n + 9 * b;
    double s = 0.0;
    for (int k = 0; k < 9; k++) {
      double d = m[k] - r[k];
      p[k] = m[k];
      s += d * d;
    }
    sq[n + b] = s;
    double a = arm[b] * sqrt(s);
    if (a > turn) turn = a;
  }
  out[0] = sqrt(moved2);
  out[1] = out[0] + turn;
}

/* hapto_clearance_sample's pointer block (predicates._CA_*). */
enum {
  CA_MODEL, CA_DATA, CA_DISTANCE, /* mjModel*, mjData*, mj_geomDistance */
  CA_INTS, CA_DOUBLES,            /* the CI_* and CD_* arrays below */
  CA_IDS, CA_ARM, CA_REFERENCE, CA_POSES, CA_SQUARES, CA_MOVES,
  CA_PAIR_INTS, CA_PAIR_DOUBLES,  /* CP_STRIDE ints, CR_STRIDE doubles a pair */
  CA_LOWER,                       /* a lower bound a pair [m] (-inf: none) */
  CA_NEAR,                        /* the broad phase's near pairs (CI_NEAR of them) */
  CA_COUNT
};
/* Ints: the geoms, their bodies, the first body, the pairs, whether there are reference poses
 * and a broad phase yet, its near pairs; out: the nearest pair's geoms. */
enum { CI_N, CI_NB, CI_BODY0, CI_PAIRS, CI_READY, CI_NEAR, CI_WHERE_I, CI_WHERE_J, CI_COUNT };
/* Doubles: the minimum so far (in and out) [m], distmax, far * distmax [m], the broad phase's
 * margin and cap [m], the near pairs' least bound [m], the slack of the skips [m], the move that
 * asks for fresh reference poses [m], how far beyond the reach a pair still counts as near [m];
 * out: the largest centre move and the largest point move [m]. */
enum {
  CD_VALUE, CD_DMAX, CD_FAR, CD_MARGIN, CD_CAP, CD_FLOOR, CD_SLACK, CD_REBASE, CD_NEAR,
  CD_MOVED, CD_SHIFT, CD_COUNT
};
/* A pair's ints: its geoms, its ends (rows of the poses' centres and of the moves), its bodies'
 * rows of the moves, whether it is unbounded (a plane: always near, never bounded). */
enum { CP_I, CP_J, CP_END_A, CP_END_B, CP_ROW_A, CP_ROW_B, CP_UNBOUNDED, CP_STRIDE };
/* A pair's doubles: its geoms' bounding radii over sqrt 2 [m], the slack of its bound [m], its
 * reach (the two bounding radii and a slack) [m]. */
enum { CR_RADIUS_A, CR_RADIUS_B, CR_SLACK, CR_REACH, CR_STRIDE };
/* What hapto_clearance_sample did: the minimum and its place unchanged, a new minimum, a new
 * minimum at a new place (CI_WHERE_*). */
enum { CLEAR_SAME = 0, CLEAR_VALUE = 1, CLEAR_WHERE = 2 };

typedef mjtNum (*mj_geom_distance_fn)(const mjModel*, mjData*, int, int, mjtNum, mjtNum*);

HAPTO_API int hapto_clearance_layout(int i) {
  static const int sizes[] = {CA_COUNT, CI_COUNT, CD_COUNT, CP_STRIDE, CR_STRIDE};
  return i >= 0 && i < 5 ? sizes[i] : -1;
}

/* The broad phase at the reference poses (the poses now): a pair is near while its centres are
 * less than its reach + cap + near apart (squared: the gap's squares summed in order), or it is
 * unbounded; the margin is the least of the far pairs' |gap| - (reach + cap) (NaN stays NaN, as
 * numpy's minimum; 0 without far pairs). */
static void clearance_broad_phase(void* const* a, int* ic, double* st, double cap) {
  const double* pos = (const double*)a[CA_POSES];
  const int* pi = (const int*)a[CA_PAIR_INTS];
  const double* pd = (const double*)a[CA_PAIR_DOUBLES];
  int* near = (int*)a[CA_NEAR];
  const double wide_by = st[CD_NEAR];
  int count = 0, any_far = 0;
  double margin = 0.0;
  for (int k = 0; k < ic[CI_PAIRS]; k++) {
    const int* p = pi + CP_STRIDE * (ptrdiff_t)k;
    const double* x = pos + 3 * (ptrdiff_t)p[CP_END_A];
    const double* y = pos + 3 * (ptrdiff_t)p[CP_END_B];
    const double r = pd[CR_STRIDE * (ptrdiff_t)k + CR_REACH] + cap;
    const double wide = r + wide_by;
    double d2 = 0.0;
    for (int c = 0; c < 3; c++) {
      const double g = x[c] - y[c];
      d2 += g * g;
    }
    if (d2 < wide * wide || p[CP_UNBOUNDED]) {
      near[count++] = k;
      continue;
    }
    const double beyond = sqrt(d2) - r;
    if (!any_far) {
      margin = beyond;
      any_far = 1;
    } else if (margin == margin && !(margin <= beyond)) {
      margin = beyond;
    }
  }
  ic[CI_NEAR] = count;
  st[CD_MARGIN] = margin;
  st[CD_CAP] = cap;
}

/* The near pairs one by one (moves from the reference poses in CA_MOVES, or none at them). */
static int clearance_near_pairs(void* const* a, int* ic, double* st, double cap, int at_reference) {
  const mjModel* m = (const mjModel*)a[CA_MODEL];
  mjData* d = (mjData*)a[CA_DATA];
  mj_geom_distance_fn distance = (mj_geom_distance_fn)a[CA_DISTANCE];
  const double* mv = (const double*)a[CA_MOVES];
  const int* near = (const int*)a[CA_NEAR];
  const int* pi = (const int*)a[CA_PAIR_INTS];
  const double* pd = (const double*)a[CA_PAIR_DOUBLES];
  double* lower = (double*)a[CA_LOWER];
  const double value = st[CD_VALUE], dmax = st[CD_DMAX], far = st[CD_FAR];
  double best = dmax, floor = INFINITY;
  int arg_i = -1, arg_j = -1;
  for (int q = 0; q < ic[CI_NEAR]; q++) {
    const int k = near[q];
    const int* p = pi + CP_STRIDE * (ptrdiff_t)k;
    const double* r = pd + CR_STRIDE * (ptrdiff_t)k;
    double ma = 0.0, mb = 0.0;
    if (!at_reference) {
      ma = mv[p[CP_END_A]] + r[CR_RADIUS_A] * mv[p[CP_ROW_A]];
      mb = mv[p[CP_END_B]] + r[CR_RADIUS_B] * mv[p[CP_ROW_B]];
    }
    double low = lower[k];
    if (low - ma - mb >= cap) { /* (-inf, no bound: never) */
      if (low < floor) floor = low;
      continue;
    }
    const double dist = distance(m, d, p[CP_I], p[CP_J], dmax, NULL);
    if (p[CP_UNBOUNDED]) {
      floor = -INFINITY;
    } else {
      const double far_d = dist >= dmax ? distance(m, d, p[CP_I], p[CP_J], far, NULL) : dist;
      low = lower[k] = far_d - r[CR_SLACK] - ma - mb;
      if (low < floor) floor = low;
    }
    if (dist < best) {
      best = dist;
      arg_i = p[CP_I];
      arg_j = p[CP_J];
    }
  }
  st[CD_FLOOR] = floor;
  if (!(best < value)) return CLEAR_SAME;
  st[CD_VALUE] = best;
  if (arg_i < 0 || !(best < dmax)) return CLEAR_VALUE;
  ic[CI_WHERE_I] = arg_i;
  ic[CI_WHERE_J] = arg_j;
  return CLEAR_WHERE;
}

/* One due sample of Clearance (see the top; returns a CLEAR_* code). */
HAPTO_API int hapto_clearance_sample(void* const* a) {
  const mjData* d = (const mjData*)a[CA_DATA];
  int* ic = (int*)a[CA_INTS];
  double* st = (double*)a[CA_DOUBLES];
  const int n = ic[CI_N], nb = ic[CI_NB], groups = ic[CI_N] + ic[CI_NB];
  const double* sq = (const double*)a[CA_SQUARES];
  double* mv = (double*)a[CA_MOVES];
  double* lower = (double*)a[CA_LOWER];
  double* ref = (double*)a[CA_REFERENCE];
  const double* poses = (const double*)a[CA_POSES];
  double bound[2];
  clearance_moves(d->geom_xpos, d->xmat + 9 * (ptrdiff_t)ic[CI_BODY0], (const int*)a[CA_IDS], n,
                  nb, (const double*)a[CA_ARM], ref, (double*)a[CA_POSES], (double*)a[CA_SQUARES],
                  bound);
  const double moved = bound[0], shift = bound[1];
  st[CD_MOVED] = moved;
  st[CD_SHIFT] = shift;
  const double value = st[CD_VALUE], dmax = st[CD_DMAX];
  const double cap = value < dmax ? value : dmax; /* Python's min(dmax, value) */
  if (!ic[CI_READY]) { /* the first sample: no bounds yet */
    for (int k = 0; k < ic[CI_PAIRS]; k++) lower[k] = -INFINITY;
    ic[CI_READY] = 1;
  } else if (cap > st[CD_CAP] || 2.0 * moved + st[CD_SLACK] >= st[CD_MARGIN] ||
             shift > st[CD_REBASE]) {
    /* fresh reference poses: the bounds carried to them, less the moves until now */
    const int* pi = (const int*)a[CA_PAIR_INTS];
    const double* pd = (const double*)a[CA_PAIR_DOUBLES];
    for (int k = 0; k < groups; k++) mv[k] = sqrt(sq[k]);
    for (int k = 0; k < ic[CI_PAIRS]; k++) {
      const int* p = pi + CP_STRIDE * (ptrdiff_t)k;
      const double* r = pd + CR_STRIDE * (ptrdiff_t)k;
      lower[k] = lower[k] - mv[p[CP_END_A]] - r[CR_RADIUS_A] * mv[p[CP_ROW_A]] - mv[p[CP_END_B]] -
                 r[CR_RADIUS_B] * mv[p[CP_ROW_B]];
    }
  } else if (st[CD_FLOOR] - 2.0 * shift >= cap) { /* every pair skipped at once */
    if (dmax < value) {
      st[CD_VALUE] = dmax;
      return CLEAR_VALUE;
    }
    return CLEAR_SAME;
  } else {
    for (int k = 0; k < groups; k++) mv[k] = sqrt(sq[k]);
    return clearance_near_pairs(a, ic, st, cap, 0);
  }
  for (int k = 0; k < 3 * n + 9 * nb; k++) ref[k] = poses[k];
  clearance_broad_phase(a, ic, st, cap);
  return clearance_near_pairs(a, ic, st, cap, 1);
}

HAPTO_API void hapto_tip_box(const double* rows, int stride, int n, double* out) {
  for (int k = 0; k < 3; k++) out[k] = out[3 + k] = rows[k];
  for (int j = 1; j < n; j++) {
    const double* x = rows + (ptrdiff_t)j * stride;
    for (int k = 0; k < 3; k++) {
      if (x[k] < out[k]) out[k] = x[k];
      if (x[k] > out[3 + k]) out[3 + k] = x[k];
    }
  }
  for (int k = 0; k < 3; k++) out[6 + k] = rows[(ptrdiff_t)(n - 1) * stride + k];
}

HAPTO_API int hapto_count_beyond(const double* rows, int stride, int n, int m, double threshold) {
  int count = 0;
  for (int j = 0; j < n; j++) {
    const double* u = rows + (ptrdiff_t)j * stride;
    int hit = 0;
    for (int k = 0; k < m; k++) {
      double a = fabs(u[k]);
      if (a != a) { /* NaN: numpy's maximum is NaN, which is not >= threshold */
        hit = 0;
        break;
      }
      if (a >= threshold) hit = 1;
    }
    count += hit;
  }
  return count;
}

HAPTO_API void* PyInit__judge(void) { return NULL; }
