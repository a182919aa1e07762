/* The per-block arithmetic of judging a run (hapto_sim.tasks.predicates; the engine's block step,
 * hapto_sim.session.run.TaskRun.step_block, calls it right after each 10-period block's
 * mj_steps, where every numpy call costs several microseconds on the cold caches).
 *
 * hapto_clearance_moves (clearance, _ClearanceGeoms.sample): the geoms' centres (rows ids[i] of
 * geom_xpos) then their bodies' orientations (nb consecutive rows of xmat) copied into poses;
 * per group the squared distance from the same group of ref (3 numbers a centre, 9 an
 * orientation, summed in order) into sq; out[0] the largest centre move [m], out[1] that plus
 * the largest arm[b] * |dR_b|_F [m], the bound on any point's move that its skips need.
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

#if defined(_WIN32)
#define HAPTO_API __declspec(dllexport)
#else
#define HAPTO_API __attribute__((visibility("default")))
#endif

#define HAPTO_JUDGE_LAYOUT 1

HAPTO_API int hapto_judge_layout(void) { return HAPTO_JUDGE_LAYOUT; }

HAPTO_API void hapto_clearance_moves(const double* geom_xpos, const double* xmat, const int* ids,
                                     int n, int nb, const double* arm, const double* ref,
                                     double* poses, double* sq, double* out) {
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
