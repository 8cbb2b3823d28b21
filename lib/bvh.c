/* bvh.c: a binary bounding volume hierarchy over triangles, spheres and disks,
 * split by the surface-area heuristic over 16 bins of centroids and stored
 * depth first (a node's first child follows it). Traversal uses a fixed
 * stack and allocates nothing. */
#include "bvh.h"

#include <float.h>
#include <math.h>
#include <string.h>

#include "alloc.h"

#define LEAF_MAX 4
#define NBINS 16
#define STACK_MAX 64

typedef struct bnode {
  double lo[3], hi[3];
  uint32_t first; /* leaf: first prim in order[]; inner: index of the second child */
  uint16_t count; /* prims in a leaf; 0 for an inner node */
  uint16_t axis;
} bnode;

struct rtf_bvh {
  bnode *nodes;
  size_t nnodes;
  uint32_t *order;
};

typedef struct box {
  double lo[3], hi[3];
} box;

static void box_empty(box *b) {
  for (int i = 0; i < 3; i++) b->lo[i] = DBL_MAX, b->hi[i] = -DBL_MAX;
}

static void box_point(box *b, const double p[3]) {
  for (int i = 0; i < 3; i++) {
    if (p[i] < b->lo[i]) b->lo[i] = p[i];
    if (p[i] > b->hi[i]) b->hi[i] = p[i];
  }
}

static void box_union(box *b, const box *c) {
  box_point(b, c->lo);
  box_point(b, c->hi);
}

static double box_area(const box *b) {
  double d[3];
  for (int i = 0; i < 3; i++) d[i] = b->hi[i] > b->lo[i] ? b->hi[i] - b->lo[i] : 0;
  return d[0] * d[1] + d[1] * d[2] + d[2] * d[0];
}

static void quadric_box(const rtf_scene_quadric *q, int sphere, box *b) {
  box_empty(b);
  double r = q->radius;
  for (int c = 0; c < 8; c++) {
    double p[3] = {c & 1 ? r : -r, c & 2 ? r : -r, sphere ? (c & 4 ? r : -r) : q->height};
    double w[3];
    for (int i = 0; i < 3; i++)
      w[i] = q->world_from_object[4 * i] * p[0] + q->world_from_object[4 * i + 1] * p[1] +
             q->world_from_object[4 * i + 2] * p[2] + q->world_from_object[4 * i + 3];
    box_point(b, w);
  }
}

static void prim_box(const rtf_scene *s, size_t i, box *b) {
  const rtf_scene_prim *pr = &s->prims[i];
  if (pr->kind == RTF_PRIM_TRIANGLE) {
    box_empty(b);
    for (int k = 0; k < 3; k++) box_point(b, s->tris[pr->index].p[k]);
  } else {
    quadric_box(&s->quads[pr->index], pr->kind == RTF_PRIM_SPHERE, b);
  }
}

typedef struct builder {
  box *boxes;
  double (*cent)[3];
  uint32_t *order;
  bnode *nodes;
  size_t nnodes;
} builder;

/* Recursive build of order[a, b); depth is bounded by the splits always
 * separating at least one primitive, and falls back to a median split. */
static void build(builder *B, size_t a, size_t b) {
  size_t me = B->nnodes++;
  bnode *n = &B->nodes[me];
  box bb, cb;
  box_empty(&bb);
  box_empty(&cb);
  for (size_t i = a; i < b; i++) {
    box_union(&bb, &B->boxes[B->order[i]]);
    box_point(&cb, B->cent[B->order[i]]);
  }
  memcpy(n->lo, bb.lo, sizeof n->lo);
  memcpy(n->hi, bb.hi, sizeof n->hi);
  size_t cnt = b - a;
  if (cnt <= LEAF_MAX) {
    n->first = (uint32_t)a;
    n->count = (uint16_t)cnt;
    return;
  }
  int axis = 0;
  for (int i = 1; i < 3; i++)
    if (cb.hi[i] - cb.lo[i] > cb.hi[axis] - cb.lo[axis]) axis = i;
  double ext = cb.hi[axis] - cb.lo[axis];
  size_t mid = a + cnt / 2;
  if (ext > 0) {
    box bins[NBINS];
    size_t bc[NBINS] = {0};
    for (int k = 0; k < NBINS; k++) box_empty(&bins[k]);
    for (size_t i = a; i < b; i++) {
      int k = (int)(NBINS * (B->cent[B->order[i]][axis] - cb.lo[axis]) / ext);
      if (k >= NBINS) k = NBINS - 1;
      bc[k]++;
      box_union(&bins[k], &B->boxes[B->order[i]]);
    }
    double best = DBL_MAX;
    int bestk = -1;
    for (int k = 0; k < NBINS - 1; k++) {
      box l, r;
      box_empty(&l);
      box_empty(&r);
      size_t nl = 0, nr = 0;
      for (int j = 0; j <= k; j++) if (bc[j]) box_union(&l, &bins[j]), nl += bc[j];
      for (int j = k + 1; j < NBINS; j++) if (bc[j]) box_union(&r, &bins[j]), nr += bc[j];
      if (!nl || !nr) continue;
      double c = box_area(&l) * (double)nl + box_area(&r) * (double)nr;
      if (c < best) best = c, bestk = k;
    }
    if (bestk >= 0) {
      size_t i = a, j = b;
      while (i < j) {
        int k = (int)(NBINS * (B->cent[B->order[i]][axis] - cb.lo[axis]) / ext);
        if (k >= NBINS) k = NBINS - 1;
        if (k <= bestk)
          i++;
        else {
          uint32_t t = B->order[i];
          B->order[i] = B->order[--j];
          B->order[j] = t;
        }
      }
      if (i > a && i < b) mid = i;
    }
  }
  n->count = 0;
  n->axis = (uint16_t)axis;
  build(B, a, mid);
  size_t second = B->nnodes;
  B->nodes[me].first = (uint32_t)second;
  build(B, mid, b);
}

int rtf_bvh_build(rtf_scene *s, rtf_bvh **out, rtf_error *err) {
  *out = NULL;
  rtf_bvh *h = rtf_calloc(1, sizeof *h);
  if (!h) return rtf_error_set(err, RTF_ENOMEM, "scene: out of memory");
  size_t n = s->nprims;
  builder B = {0};
  B.boxes = rtf_malloc_array(n ? n : 1, sizeof *B.boxes);
  B.cent = rtf_malloc_array(n ? n : 1, sizeof *B.cent);
  h->order = rtf_malloc_array(n ? n : 1, sizeof *h->order);
  h->nodes = rtf_malloc_array(n ? 2 * n : 1, sizeof *h->nodes);
  if (!B.boxes || !B.cent || !h->order || !h->nodes || n > UINT32_MAX / 2) {
    rtf_free(B.boxes);
    rtf_free(B.cent);
    rtf_bvh_free(h);
    return rtf_error_set(err, RTF_ENOMEM, "scene: out of memory for %zu primitives", n);
  }
  box all;
  box_empty(&all);
  for (size_t i = 0; i < n; i++) {
    prim_box(s, i, &B.boxes[i]);
    for (int k = 0; k < 3; k++) B.cent[i][k] = 0.5 * (B.boxes[i].lo[k] + B.boxes[i].hi[k]);
    box_union(&all, &B.boxes[i]);
    h->order[i] = (uint32_t)i;
  }
  B.order = h->order;
  B.nodes = h->nodes;
  if (n) build(&B, 0, n);
  h->nnodes = B.nnodes;
  rtf_free(B.boxes);
  rtf_free(B.cent);
  if (n) {
    memcpy(s->bounds[0], all.lo, sizeof all.lo);
    memcpy(s->bounds[1], all.hi, sizeof all.hi);
  }
  *out = h;
  return RTF_OK;
}

void rtf_bvh_free(rtf_bvh *h) {
  if (!h) return;
  rtf_free(h->nodes);
  rtf_free(h->order);
  rtf_free(h);
}

static int slab(const bnode *n, const double o[3], const double inv[3], double tmin, double tmax) {
  for (int i = 0; i < 3; i++) {
    double t0 = (n->lo[i] - o[i]) * inv[i], t1 = (n->hi[i] - o[i]) * inv[i];
    if (t0 > t1) {
      double t = t0;
      t0 = t1;
      t1 = t;
    }
    /* NaN from 0 * inf (a ray in a slab's plane) must not reject the box */
    if (t0 > tmin) tmin = t0;
    if (t1 < tmax) tmax = t1;
    if (tmin > tmax) return 0;
  }
  return 1;
}

static void to_object(const double m[12], const double o[3], const double d[3], double oo[3],
                      double od[3]) {
  for (int i = 0; i < 3; i++) {
    oo[i] = m[4 * i] * o[0] + m[4 * i + 1] * o[1] + m[4 * i + 2] * o[2] + m[4 * i + 3];
    od[i] = m[4 * i] * d[0] + m[4 * i + 1] * d[1] + m[4 * i + 2] * d[2];
  }
}

/* Ray-primitive test: the t of the nearest hit in (tmin, tmax), or -1; uvw
 * gets barycentrics (triangles) or the object-space hit point (quadrics). */
static double hit_prim(const rtf_scene *s, size_t pi, const double o[3], const double d[3],
                       double tmin, double tmax, double uvw[3]) {
  const rtf_scene_prim *pr = &s->prims[pi];
  if (pr->kind == RTF_PRIM_TRIANGLE) {
    const rtf_scene_triangle *t = &s->tris[pr->index];
    double e1[3], e2[3], pv[3], tv[3], qv[3];
    for (int i = 0; i < 3; i++) e1[i] = t->p[1][i] - t->p[0][i], e2[i] = t->p[2][i] - t->p[0][i];
    pv[0] = d[1] * e2[2] - d[2] * e2[1];
    pv[1] = d[2] * e2[0] - d[0] * e2[2];
    pv[2] = d[0] * e2[1] - d[1] * e2[0];
    double det = e1[0] * pv[0] + e1[1] * pv[1] + e1[2] * pv[2];
    if (det == 0) return -1;
    double id = 1 / det;
    for (int i = 0; i < 3; i++) tv[i] = o[i] - t->p[0][i];
    double u = (tv[0] * pv[0] + tv[1] * pv[1] + tv[2] * pv[2]) * id;
    if (u < 0 || u > 1) return -1;
    qv[0] = tv[1] * e1[2] - tv[2] * e1[1];
    qv[1] = tv[2] * e1[0] - tv[0] * e1[2];
    qv[2] = tv[0] * e1[1] - tv[1] * e1[0];
    double v = (d[0] * qv[0] + d[1] * qv[1] + d[2] * qv[2]) * id;
    if (v < 0 || u + v > 1) return -1;
    double tt = (e2[0] * qv[0] + e2[1] * qv[1] + e2[2] * qv[2]) * id;
    if (!(tt > tmin && tt < tmax)) return -1;
    uvw[0] = 1 - u - v, uvw[1] = u, uvw[2] = v;
    return tt;
  }
  const rtf_scene_quadric *q = &s->quads[pr->index];
  double oo[3], od[3];
  to_object(q->object_from_world, o, d, oo, od);
  double tt;
  if (pr->kind == RTF_PRIM_SPHERE) {
    double a = od[0] * od[0] + od[1] * od[1] + od[2] * od[2];
    double b = oo[0] * od[0] + oo[1] * od[1] + oo[2] * od[2];
    double c = oo[0] * oo[0] + oo[1] * oo[1] + oo[2] * oo[2] - q->radius * q->radius;
    double disc = b * b - a * c;
    if (disc < 0) return -1;
    double sq = sqrt(disc);
    /* the stable form of the two roots */
    double qq = b < 0 ? -b + sq : -b - sq;
    double t0 = c / qq, t1 = qq / a;
    if (qq == 0) t0 = t1 = -b / a;
    if (t0 > t1) {
      double x = t0;
      t0 = t1;
      t1 = x;
    }
    tt = t0 > tmin ? t0 : t1;
    if (!(tt > tmin && tt < tmax)) return -1;
  } else {
    if (od[2] == 0) return -1;
    tt = (q->height - oo[2]) / od[2];
    if (!(tt > tmin && tt < tmax)) return -1;
    double x = oo[0] + tt * od[0], y = oo[1] + tt * od[1];
    if (x * x + y * y > q->radius * q->radius) return -1;
  }
  for (int i = 0; i < 3; i++) uvw[i] = oo[i] + tt * od[i];
  return tt;
}

static double traverse(const rtf_scene *s, const double o[3], const double d[3], double tmin,
                       double tmax, int any, size_t *hitprim, double uvw[3]) {
  const rtf_bvh *h = s->bvh;
  if (!h || !h->nnodes) return -1;
  double inv[3] = {1 / d[0], 1 / d[1], 1 / d[2]};
  uint32_t stack[STACK_MAX];
  int sp = 0;
  uint32_t node = 0;
  double best = -1;
  for (;;) {
    const bnode *n = &h->nodes[node];
    if (slab(n, o, inv, tmin, tmax)) {
      if (n->count) {
        for (uint32_t k = 0; k < n->count; k++) {
          uint32_t pi = h->order[n->first + k];
          double w[3];
          double t = hit_prim(s, pi, o, d, tmin, tmax, w);
          if (t > 0) {
            best = t;
            tmax = t;
            *hitprim = pi;
            memcpy(uvw, w, sizeof w);
            if (any) return best;
          }
        }
      } else if (sp < STACK_MAX) {
        /* visit the child on the ray's side of the split first */
        uint32_t a = node + 1, b = n->first;
        if (d[n->axis] < 0) {
          uint32_t t = a;
          a = b;
          b = t;
        }
        stack[sp++] = b;
        node = a;
        continue;
      }
    }
    if (!sp) break;
    node = stack[--sp];
  }
  return best;
}

int rtf_scene_occluded(const rtf_scene *s, const double o[3], const double d[3], double tmin,
                       double tmax) {
  size_t pi;
  double w[3];
  return traverse(s, o, d, tmin, tmax, 1, &pi, w) > 0;
}

int rtf_scene_intersect(const rtf_scene *s, const double o[3], const double d[3], double tmin,
                        double tmax, rtf_hit *hit) {
  size_t pi = 0;
  double w[3];
  double t = traverse(s, o, d, tmin, tmax, 0, &pi, w);
  if (!(t > 0)) return 0;
  const rtf_scene_prim *pr = &s->prims[pi];
  hit->t = t;
  hit->prim = pi;
  for (int i = 0; i < 3; i++) hit->p[i] = o[i] + t * d[i];
  if (pr->kind == RTF_PRIM_TRIANGLE) {
    const rtf_scene_triangle *tr = &s->tris[pr->index];
    memcpy(hit->ng, tr->ng, sizeof hit->ng);
    for (int k = 0; k < 2; k++)
      hit->uv[k] = w[0] * tr->uv[0][k] + w[1] * tr->uv[1][k] + w[2] * tr->uv[2][k];
    if (tr->has_n) {
      double l2 = 0;
      for (int i = 0; i < 3; i++) {
        hit->ns[i] = w[0] * tr->n[0][i] + w[1] * tr->n[1][i] + w[2] * tr->n[2][i];
        l2 += hit->ns[i] * hit->ns[i];
      }
      double l = sqrt(l2);
      if (l > 0)
        for (int i = 0; i < 3; i++) hit->ns[i] /= l;
      else
        memcpy(hit->ns, hit->ng, sizeof hit->ns);
    } else {
      memcpy(hit->ns, hit->ng, sizeof hit->ns);
    }
    return 1;
  }
  const rtf_scene_quadric *q = &s->quads[pr->index];
  double no[3];
  if (pr->kind == RTF_PRIM_SPHERE) {
    for (int i = 0; i < 3; i++) no[i] = w[i] / q->radius;
    double phi = atan2(w[1], w[0]);
    if (phi < 0) phi += 2 * M_PI;
    double c = w[2] / q->radius;
    c = c < -1 ? -1 : c > 1 ? 1 : c;
    /* pbrt: u = phi / phimax, v from theta(zmin) = pi to theta(zmax) = 0 */
    hit->uv[0] = phi / (2 * M_PI);
    hit->uv[1] = 1 - acos(c) / M_PI;
  } else {
    no[0] = no[1] = 0;
    no[2] = 1;
    double phi = atan2(w[1], w[0]);
    if (phi < 0) phi += 2 * M_PI;
    hit->uv[0] = phi / (2 * M_PI);
    hit->uv[1] = 1 - sqrt(w[0] * w[0] + w[1] * w[1]) / q->radius;
  }
  /* object normal to world by the inverse transpose */
  const double *m = q->object_from_world;
  double l2 = 0;
  for (int i = 0; i < 3; i++) {
    hit->ng[i] = m[i] * no[0] + m[4 + i] * no[1] + m[8 + i] * no[2];
    l2 += hit->ng[i] * hit->ng[i];
  }
  double l = sqrt(l2);
  for (int i = 0; i < 3; i++) hit->ng[i] /= l;
  memcpy(hit->ns, hit->ng, sizeof hit->ns);
  return 1;
}
