/* Nearest point of a closed triangle mesh and the pseudo-normal inside test
 * (hapto_sim.virtual_fixtures.mesh_region.MeshRegion, the 1 kHz query of a mesh fixture).
 *
 * hapto_mesh_build: an AABB tree over the triangles (median split of the centroids along the
 * longest axis of their box, leaves of at most LEAF triangles), written into caller-owned
 * arrays. hapto_mesh_query: depth-first descent, nearer child first, pruned by the squared
 * distance to each node's box; per triangle the closest point and its feature (face, edge or
 * corner; Ericson, Real-Time Collision Detection, 5.1.5); the sign from the angle-weighted
 * pseudo-normal of that feature (Baerentzen & Aanaes, 2005), as MeshRegion's coal reference
 * does (tests/test_fixture_queries.py: both against a brute force over all triangles).
 *
 * C99, no CPython API; loaded with ctypes. Any change to the array layout below must bump
 * HAPTO_MESH_LAYOUT (the loader refuses another one).
 */

#include <math.h>
#include <stddef.h>

#if defined(_WIN32)
#define HAPTO_API __declspec(dllexport)
#else
#define HAPTO_API __attribute__((visibility("default")))
#endif

#define HAPTO_MESH_LAYOUT 1
/* Per triangle (in tree order): v0, v1, v2 (9), pseudo-normals of the face (3), of the edges
 * v0v1, v1v2, v2v0 (9) and of the corners v0, v1, v2 (9), then its index in the mesh (1). */
#define TRI_STRIDE 31
#define LEAF 4
#define MAX_DEPTH 128

HAPTO_API int hapto_mesh_layout(int which) {
  switch (which) {
    case 0: return HAPTO_MESH_LAYOUT;
    case 1: return TRI_STRIDE;
    default: return -1;
  }
}

/* ------------------------------------------------------------------------------ build */
static double centre(const double* tri, const int* order, int i, int axis) {
  const double* t = tri + (size_t)order[i] * 9;
  return t[axis] + t[3 + axis] + t[6 + axis];
}

/* Quickselect: order[lo..hi) partially sorted so that order[k] has the k-th centroid. */
static void select_kth(const double* tri, int* order, int lo, int hi, int k, int axis) {
  while (hi - lo > 1) {
    double pivot = centre(tri, order, lo + (hi - lo) / 2, axis);
    int i = lo, j = hi - 1;
    while (i <= j) {
      while (centre(tri, order, i, axis) < pivot) i++;
      while (centre(tri, order, j, axis) > pivot) j--;
      if (i <= j) {
        int t = order[i];
        order[i] = order[j];
        order[j] = t;
        i++;
        j--;
      }
    }
    if (k <= j) {
      hi = j + 1;
    } else if (k >= i) {
      lo = i;
    } else {
      return;
    }
  }
}

typedef struct {
  const double* tri;
  int* order;
  double* box;  /* per node: lo xyz, hi xyz */
  int* node;    /* per node: (left, right) children, or (-1 - first, count) for a leaf */
  int count;
} Builder;

static int build(Builder* b, int lo, int hi, int depth) {
  int id = b->count++;
  double* bx = b->box + (size_t)id * 6;
  double clo[3], chi[3];
  for (int a = 0; a < 3; a++) {
    bx[a] = INFINITY;
    bx[3 + a] = -INFINITY;
    clo[a] = INFINITY;
    chi[a] = -INFINITY;
  }
  for (int i = lo; i < hi; i++) {
    const double* t = b->tri + (size_t)b->order[i] * 9;
    for (int a = 0; a < 3; a++) {
      for (int v = 0; v < 3; v++) {
        double x = t[3 * v + a];
        if (x < bx[a]) bx[a] = x;
        if (x > bx[3 + a]) bx[3 + a] = x;
      }
      double c = centre(b->tri, b->order, i, a);
      if (c < clo[a]) clo[a] = c;
      if (c > chi[a]) chi[a] = c;
    }
  }
  int axis = 0;
  for (int a = 1; a < 3; a++) {
    if (chi[a] - clo[a] > chi[axis] - clo[axis]) axis = a;
  }
  if (hi - lo <= LEAF || depth >= MAX_DEPTH - 2 || !(chi[axis] > clo[axis])) {
    b->node[2 * id] = -1 - lo;
    b->node[2 * id + 1] = hi - lo;
    return id;
  }
  int mid = lo + (hi - lo) / 2;
  select_kth(b->tri, b->order, lo, hi, mid, axis);
  int left = build(b, lo, mid, depth + 1);
  int right = build(b, mid, hi, depth + 1);
  b->node[2 * id] = left;
  b->node[2 * id + 1] = right;
  return id;
}

/* The tree over nf triangles tri (nf x 9: v0, v1, v2): order (nf) receives the triangles in
 * tree order, box (2 nf x 6) and node (2 nf x 2) the nodes, root first. Returns the number of
 * nodes, or -1 if nf < 1. */
HAPTO_API int hapto_mesh_build(int nf, const double* tri, int* order, double* box, int* node) {
  if (nf < 1) return -1;
  for (int i = 0; i < nf; i++) order[i] = i;
  Builder b = {tri, order, box, node, 0};
  build(&b, 0, nf, 0);
  return b.count;
}

/* ------------------------------------------------------------------------------ query */
/* Closest point s of triangle (a, b, c) to p and its feature: 0 face, 1..3 the edges ab, bc,
 * ca, 4..6 the corners a, b, c. Returns |p - s|^2. */
static double closest_on_triangle(const double* a, const double* b, const double* c,
                                  const double* p, double* s, int* feature) {
  double ab[3], ac[3], ap[3];
  for (int i = 0; i < 3; i++) {
    ab[i] = b[i] - a[i];
    ac[i] = c[i] - a[i];
    ap[i] = p[i] - a[i];
  }
  double d1 = ab[0] * ap[0] + ab[1] * ap[1] + ab[2] * ap[2];
  double d2 = ac[0] * ap[0] + ac[1] * ap[1] + ac[2] * ap[2];
  int f;
  double u = 0.0, v = 0.0; /* s = a + u ab + v ac */
  if (d1 <= 0.0 && d2 <= 0.0) {
    f = 4;
  } else {
    double bp[3] = {p[0] - b[0], p[1] - b[1], p[2] - b[2]};
    double d3 = ab[0] * bp[0] + ab[1] * bp[1] + ab[2] * bp[2];
    double d4 = ac[0] * bp[0] + ac[1] * bp[1] + ac[2] * bp[2];
    double cp[3] = {p[0] - c[0], p[1] - c[1], p[2] - c[2]};
    double d5 = ab[0] * cp[0] + ab[1] * cp[1] + ab[2] * cp[2];
    double d6 = ac[0] * cp[0] + ac[1] * cp[1] + ac[2] * cp[2];
    double vc = d1 * d4 - d3 * d2, vb = d5 * d2 - d1 * d6, va = d3 * d6 - d5 * d4;
    if (d3 >= 0.0 && d4 <= d3) {
      f = 5;
      u = 1.0;
    } else if (d6 >= 0.0 && d5 <= d6) {
      f = 6;
      v = 1.0;
    } else if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) {
      f = 1;
      u = d1 / (d1 - d3);
    } else if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) {
      f = 3;
      v = d2 / (d2 - d6);
    } else if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
      f = 2;
      double w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
      u = 1.0 - w;
      v = w;
    } else {
      double den = va + vb + vc;
      if (den > 0.0) {
        f = 0;
        u = vb / den;
        v = vc / den;
      } else { /* degenerate triangle: its first corner */
        f = 4;
      }
    }
  }
  double r2 = 0.0;
  for (int i = 0; i < 3; i++) {
    s[i] = a[i] + u * ab[i] + v * ac[i];
    double d = p[i] - s[i];
    r2 += d * d;
  }
  *feature = f;
  return r2;
}

static double box_distance2(const double* bx, const double* p) {
  double r2 = 0.0;
  for (int a = 0; a < 3; a++) {
    double d = p[a] < bx[a] ? bx[a] - p[a] : (p[a] > bx[3 + a] ? p[a] - bx[3 + a] : 0.0);
    r2 += d * d;
  }
  return r2;
}

/* out: phi (signed distance, < 0 inside), n (outward unit direction), s (nearest surface
 * point), the triangle's index in the mesh. Returns 0, or -1 for a bad tree. */
HAPTO_API int hapto_mesh_query(const double* box, const int* node, const double* tris,
                               const double* p, double* out) {
  int stack[MAX_DEPTH];
  int top = 0;
  stack[top++] = 0;
  double best = INFINITY, s[3] = {0.0, 0.0, 0.0};
  int best_tri = -1, best_feature = 0;
  while (top > 0) {
    int id = stack[--top];
    if (box_distance2(box + (size_t)id * 6, p) >= best) continue;
    int first = node[2 * id], second = node[2 * id + 1];
    if (first < 0) {
      int start = -1 - first;
      for (int k = start; k < start + second; k++) {
        const double* t = tris + (size_t)k * TRI_STRIDE;
        double q[3];
        int f;
        double r2 = closest_on_triangle(t, t + 3, t + 6, p, q, &f);
        if (r2 < best) {
          best = r2;
          best_tri = k;
          best_feature = f;
          s[0] = q[0];
          s[1] = q[1];
          s[2] = q[2];
        }
      }
      continue;
    }
    if (top + 2 > MAX_DEPTH) return -1;
    /* Push the farther child first so that the nearer one is searched first. */
    double dl = box_distance2(box + (size_t)first * 6, p);
    double dr = box_distance2(box + (size_t)second * 6, p);
    if (dl <= dr) {
      stack[top++] = second;
      stack[top++] = first;
    } else {
      stack[top++] = first;
      stack[top++] = second;
    }
  }
  if (best_tri < 0) return -1;
  const double* t = tris + (size_t)best_tri * TRI_STRIDE;
  const double* m = t + 9 + 3 * best_feature; /* face, edges 1..3, corners 4..6 */
  double d[3] = {p[0] - s[0], p[1] - s[1], p[2] - s[2]};
  int inside = d[0] * m[0] + d[1] * m[1] + d[2] * m[2] < 0.0;
  double dist = sqrt(best);
  out[0] = inside ? -dist : dist;
  if (dist > 1e-12) {
    double k = inside ? -1.0 / dist : 1.0 / dist;
    for (int i = 0; i < 3; i++) out[1 + i] = d[i] * k;
  } else {
    for (int i = 0; i < 3; i++) out[1 + i] = t[9 + i];
  }
  for (int i = 0; i < 3; i++) out[4 + i] = s[i];
  out[7] = t[30];
  return 0;
}
