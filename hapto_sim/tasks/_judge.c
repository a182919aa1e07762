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
 * hapto_judge_block (the engine's block judge, predicates.BlockJudge): one call of (model, data,
 * a hapto_block_judge) after a block of n periods from record row `row`: every compiled state
 * predicate's measure (joint displacement, body/site distances, body displacement; the norm is
 * sqrt of the sum of squares in order, what numpy's 3-vector dot gives: the loader checks that
 * at load and falls back if not), the contact scan of every collision predicate (its groups'
 * geom masks; the deepest contact, the first of equals, as Collision._observe), the block's
 * tool-tip box (as hapto_tip_box) and, per forbidden region of a tip predicate, the exact
 * skips of ForbiddenEntry._observe_block (0: the block changes nothing; 1: the last tip is kept
 * for the batch's closest approach, here in `kept` while no region of the block is measured;
 * 2: Python measures), and every valve-saturation predicate's count of the block's periods
 * (hapto_count_beyond over the valve columns). The state predicates' value, best and whether
 * they ever held and the saturation counts are kept here within a batch (_Threshold._take's rule; Python loads and
 * stores them at a batch's ends). Returns a bit mask of what Python must look at (HAPTO_SEEN_*);
 * 0 is the common case.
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

#define HAPTO_JUDGE_LAYOUT 3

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

/* ---------------------------------------------------------------- the block judge */

enum { /* a state predicate's measure (state_kind) */
  HAPTO_JOINT = 0,         /* qpos[ids[0]] − ref[0], |·| if ids[1] */
  HAPTO_BODY_BODY = 1,     /* |xpos[ids[0]] − xpos[ids[1]]| */
  HAPTO_BODY_SITE = 2,     /* |xpos[ids[0]] − site_xpos[ids[1]]| */
  HAPTO_SITE_SITE = 3,     /* |site_xpos[ids[0]] − site_xpos[ids[1]]| */
  HAPTO_BODY_MOVED = 4,    /* |xpos[ids[0]] − ref| */
  HAPTO_BODY_ALONG = 5     /* (xpos[ids[0]] − ref) · axis */
};

enum { /* the bits hapto_judge_block returns */
  HAPTO_SEEN_CONTACT = 1,  /* a collision predicate has a contact (coll_hit >= 0) */
  HAPTO_SEEN_REGION = 2,   /* a forbidden region's slot is not skipped (slot_code != 0) */
  HAPTO_SEEN_REF = 4,      /* a state predicate took its reference (state_has_ref set now) */
  HAPTO_SEEN_SATURATED = 8 /* a valve-saturation predicate's fraction is beyond its bound */
};

enum { /* a state predicate's verdict (state_flags[2i + 1]): _Threshold._take's */
  HAPTO_LO = 1,    /* it holds only at value >= lo */
  HAPTO_HI = 2,    /* it holds only at value <= hi */
  HAPTO_LOWER = 4  /* a lower value is better */
};

/* Slot layout (HAPTO_SLOT doubles each): the anchor (1.0: set), its last tip (3), its signed
 * distance, the region's bounding box (lo 3, hi 3). */
#define HAPTO_SLOT 11

typedef struct {
  const mjModel* model; /* (hapto_judge_block_of's) */
  const mjData* data;
  int n_state;
  const int* state_kind;    /* per state predicate */
  const int* state_ids;     /* 2 each */
  const double* state_axis; /* 3 each */
  double* state_ref;        /* 3 each: the initial q (one) or position */
  int* state_has_ref;       /* 0 until the first measure takes state_ref */
  double* state_take;       /* 4 each: the value, the best so far (both in and out), lo, hi */
  int* state_flags;         /* 2 each: ever held (in and out), HAPTO_LO | HAPTO_HI | HAPTO_LOWER */
  int n_coll;
  const unsigned char* coll_in; /* 2 * ngeom each: group a's mask, then group b's */
  const double* coll_limit;     /* −min_depth each [m] */
  int* coll_hit;                /* out: the deepest contact (−1: none) */
  double* coll_pen;             /* out: its penetration [m] */
  const double* rows;           /* the record rows (row-major) */
  int stride, tip, time;        /* their width, the tip's first column, the time's column */
  int n_slot;
  const int* slot_entry;        /* the tip predicate of each slot */
  const double* slot;           /* HAPTO_SLOT each */
  const double* entry;          /* 2 each: depth, margin [m] */
  double slack;                 /* the skips' slack [m] */
  int* slot_code;               /* out */
  double* out;                  /* out: the tips' box (9: lo, hi, last) then the block's last time */
  int* kept;                    /* a slot whose block's last tip is kept (code 1), in order */
  double* kept_tip;             /* 3 each: that tip */
  int kept_room, n_kept;        /* room in kept, the entries so far (Python takes and zeroes them) */
  int n_sat;                    /* valve-saturation predicates */
  int valve, n_valve;           /* the rows' first valve column, how many */
  const double* sat_bound;      /* 2 each: the threshold [V], the largest fraction */
  int* sat_count;               /* 2 each: periods, saturated periods (in and out) */
} hapto_block_judge;

static double dist3(const double* a, const double* b) {
  double x = a[0] - b[0], y = a[1] - b[1], z = a[2] - b[2];
  return sqrt(x * x + y * y + z * z);
}

static double along3(const double* p, const double* ref, const double* a) {
  return (p[0] - ref[0]) * a[0] + (p[1] - ref[1]) * a[1] + (p[2] - ref[2]) * a[2];
}

/* The two measures of the state predicates on n triples of 3-vectors (a, b, axis): out[2i]
 * |a − b|, out[2i + 1] (a − b) · axis (the loader compares them with numpy's at load). */
HAPTO_API void hapto_judge_norms(const double* v, int n, double* out) {
  for (int i = 0; i < n; i++) {
    const double* a = v + 9 * i;
    out[2 * i] = dist3(a, a + 3);
    out[2 * i + 1] = along3(a, a + 3, a + 6);
  }
}

static int state_measures(const mjData* d, hapto_block_judge* s) {
  int seen = 0;
  for (int i = 0; i < s->n_state; i++) {
    const int* ids = s->state_ids + 2 * i;
    double* ref = s->state_ref + 3 * i;
    double v;
    switch (s->state_kind[i]) {
      case HAPTO_JOINT: {
        double q = d->qpos[ids[0]];
        if (!s->state_has_ref[i]) {
          ref[0] = q;
          s->state_has_ref[i] = 1;
          seen |= HAPTO_SEEN_REF;
        }
        v = q - ref[0];
        if (ids[1]) v = fabs(v);
        break;
      }
      case HAPTO_BODY_BODY:
        v = dist3(d->xpos + 3 * ids[0], d->xpos + 3 * ids[1]);
        break;
      case HAPTO_BODY_SITE:
        v = dist3(d->xpos + 3 * ids[0], d->site_xpos + 3 * ids[1]);
        break;
      case HAPTO_SITE_SITE:
        v = dist3(d->site_xpos + 3 * ids[0], d->site_xpos + 3 * ids[1]);
        break;
      default: { /* HAPTO_BODY_MOVED, HAPTO_BODY_ALONG */
        const double* p = d->xpos + 3 * ids[0];
        if (!s->state_has_ref[i]) {
          ref[0] = p[0], ref[1] = p[1], ref[2] = p[2];
          s->state_has_ref[i] = 1;
          seen |= HAPTO_SEEN_REF;
        }
        if (s->state_kind[i] == HAPTO_BODY_MOVED) {
          v = dist3(p, ref);
        } else {
          v = along3(p, ref, s->state_axis + 3 * i);
        }
      }
    }
    /* _Threshold._take: the value now, the best so far, whether it ever held */
    double* take = s->state_take + 4 * i;
    int* flags = s->state_flags + 2 * i;
    int f = flags[1];
    take[0] = v;
    double best = take[1];
    if (isnan(best) || ((f & HAPTO_LOWER) ? v < best : v > best)) take[1] = v;
    if ((!(f & HAPTO_LO) || v >= take[2]) && (!(f & HAPTO_HI) || v <= take[3])) flags[0] = 1;
  }
  return seen;
}

static int contact_scan(const mjModel* m, const mjData* d, hapto_block_judge* s) {
  int seen = 0, ng = m->ngeom;
  for (int c = 0; c < s->n_coll; c++) {
    const unsigned char* in_a = s->coll_in + (ptrdiff_t)2 * ng * c;
    const unsigned char* in_b = in_a + ng;
    double limit = s->coll_limit[c], pen = -INFINITY;
    int hit = -1;
    for (int k = 0; k < d->ncon; k++) {
      double x = d->contact[k].dist;
      if (!(x < limit)) continue;
      int g1 = d->contact[k].geom[0], g2 = d->contact[k].geom[1];
      if (g1 < 0) g1 += ng; /* a flex's −1: the last geom, as Python's index */
      if (g2 < 0) g2 += ng;
      if (((in_a[g1] && in_b[g2]) || (in_b[g1] && in_a[g2])) && -x > pen) {
        hit = k;
        pen = -x;
      }
    }
    s->coll_hit[c] = hit;
    s->coll_pen[c] = pen;
    if (hit >= 0) seen |= HAPTO_SEEN_CONTACT;
  }
  return seen;
}

static int region_skips(hapto_block_judge* s, const double* box) {
  const double *lo = box, *hi = box + 3;
  int seen = 0, kept = 0;
  for (int i = 0; i < s->n_slot; i++) {
    const double* q = s->slot + HAPTO_SLOT * i;
    const double* e = s->entry + 2 * s->slot_entry[i];
    double depth = e[0], margin = e[1];
    int code = 2;
    if (q[0] != 0.0) { /* ForbiddenEntry._observe_block's anchor test */
      double ax = q[1], ay = q[2], az = q[3], r = hi[0] - ax, t;
      if ((t = ax - lo[0]) > r) r = t;
      if ((t = hi[1] - ay) > r) r = t;
      if ((t = ay - lo[1]) > r) r = t;
      if ((t = hi[2] - az) > r) r = t;
      if ((t = az - lo[2]) > r) r = t;
      r = 1.7320508075688772 * r; /* √3, math.sqrt(3.0) */
      if (r - q[4] + s->slack <= depth) {
        s->slot_code[i] = 0;
        continue;
      }
      if (r - q[4] + s->slack <= margin) {
        s->slot_code[i] = 1;
        kept++;
        continue;
      }
    }
    { /* its box test */
      const double* b = q + 5;
      double dx = hi[0] < b[0] ? b[0] - hi[0] : (lo[0] > b[3] ? lo[0] - b[3] : 0.0);
      double dy = hi[1] < b[1] ? b[1] - hi[1] : (lo[1] > b[4] ? lo[1] - b[4] : 0.0);
      double dz = hi[2] < b[2] ? b[2] - hi[2] : (lo[2] > b[5] ? lo[2] - b[5] : 0.0);
      double outside2 = dx * dx + dy * dy + dz * dz;
      if (outside2 > 0.0 && -sqrt(outside2) < depth) code = 0;
    }
    s->slot_code[i] = code;
    if (code) seen = HAPTO_SEEN_REGION;
  }
  /* Only slots kept (no region measured): keep them here, in order, for Python to take at the
   * batch's end or before it next measures (else Python acts on every slot of the block). */
  if (!seen && kept) {
    if (s->n_kept + kept > s->kept_room) return HAPTO_SEEN_REGION;
    for (int i = 0; i < s->n_slot; i++) {
      if (s->slot_code[i] == 1) {
        double* tip = s->kept_tip + 3 * s->n_kept;
        tip[0] = box[6], tip[1] = box[7], tip[2] = box[8];
        s->kept[s->n_kept++] = i;
      }
    }
  }
  return seen;
}

static int saturation_counts(hapto_block_judge* s, const double* rows, int n) {
  int seen = 0;
  for (int i = 0; i < s->n_sat; i++) {
    int* c = s->sat_count + 2 * i;
    c[0] += n;
    c[1] += hapto_count_beyond(rows + s->valve, s->stride, n, s->n_valve, s->sat_bound[2 * i]);
    /* ValveSaturation.holding: saturated / samples > max_fraction (the same division) */
    if ((double)c[1] / (double)c[0] > s->sat_bound[2 * i + 1]) seen = HAPTO_SEEN_SATURATED;
  }
  return seen;
}

HAPTO_API int hapto_judge_block(const mjModel* m, const mjData* d, hapto_block_judge* s, int row,
                                int n) {
  int seen = state_measures(d, s) | contact_scan(m, d, s);
  const double* rows = s->rows + (ptrdiff_t)row * s->stride;
  if (s->n_sat) seen |= saturation_counts(s, rows, n);
  if (s->n_slot) {
    hapto_tip_box(rows + s->tip, s->stride, n, s->out);
    seen |= region_skips(s, s->out);
  }
  s->out[9] = rows[(ptrdiff_t)(n - 1) * s->stride + s->time];
  return seen;
}

/* hapto_judge_block on the struct's own model and data (ctypes' entry: fewer arguments to
 * convert). */
HAPTO_API int hapto_judge_block_of(hapto_block_judge* s, int row, int n) {
  return hapto_judge_block(s->model, s->data, s, row, n);
}

HAPTO_API void* PyInit__judge(void) { return NULL; }
