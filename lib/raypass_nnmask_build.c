/* raypass_nnmask_build.c: building the nearest-neighbour mask
 * (raypass_nnmask.c) with FLANN: the frame and grid size from the data,
 * each slice's signed distances from the nearest labelled samples and
 * boundary points, and the method's fit from rtf_raypass_samples. */
#include <flann/flann.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raypass_nnmask_impl.h"

static int dcmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return x < y ? -1 : x > y;
}

typedef struct tree {
  flann_index_t idx;
  struct FLANNParameters fp;
  size_t n;
} tree;

static void params(struct FLANNParameters *fp) {
  *fp = DEFAULT_FLANN_PARAMETERS;
  fp->algorithm = FLANN_INDEX_KDTREE_SINGLE;
  fp->checks = FLANN_CHECKS_UNLIMITED; /* exact, deterministic */
  fp->cores = 1;
  fp->log_level = FLANN_LOG_NONE;
  fp->random_seed = 1;
}

/* A tree over n points xy (borrowed; n may be 0: no tree). */
static int tree_build(tree *t, double *xy, size_t n) {
  params(&t->fp);
  t->n = n;
  t->idx = NULL;
  if (n == 0) return 1;
  float speedup;
  t->idx = flann_build_index_double(xy, (int)n, 2, &speedup, &t->fp);
  return t->idx != NULL;
}

static void tree_free(tree *t) {
  if (t->idx) flann_free_index_double(t->idx, &t->fp);
  t->idx = NULL;
}

/* Nearest kn points of each of nq queries: indices and squared distances. */
static int tree_query(tree *t, double *q, size_t nq, int kn, int *idx, double *d2) {
  if (nq == 0) return 1;
  return flann_find_nearest_neighbors_index_double(t->idx, q, (int)nq, idx, d2, kn, &t->fp) == 0;
}

/* Growable point list. */
typedef struct pts {
  double *xy;
  uint8_t *lab;
  size_t n, cap;
} pts;

static int pts_add(pts *p, double x, double y, int lab) {
  if (p->n == p->cap) {
    size_t c = p->cap ? 2 * p->cap : 256;
    double *xy = rtf_realloc(p->xy, 2 * c * sizeof *xy);
    if (!xy) return 0;
    p->xy = xy;
    uint8_t *l = rtf_realloc(p->lab, c);
    if (!l) return 0;
    p->lab = l;
    p->cap = c;
  }
  p->xy[2 * p->n] = x, p->xy[2 * p->n + 1] = y, p->lab[p->n] = (uint8_t)lab;
  p->n++;
  return 1;
}

static void pts_free(pts *p) {
  rtf_free(p->xy), rtf_free(p->lab);
  memset(p, 0, sizeof *p);
}

/* Per height: what the frame and the grid size are chosen from. */
typedef struct hinfo {
  size_t a, n;          /* samples [a, a + n) in the height-sorted order */
  size_t ba, bn;        /* boundary points [ba, ba + bn) */
  int have;             /* anything passes (a sample or a boundary point) */
  double sp;            /* samples' median nearest-neighbour distance */
  double res;           /* data resolution (see the file comment) */
  double xmax, y0, y1;  /* passing extent */
} hinfo;

/* Signed distances of slice k's nodes into vals (quantised). */
static int fill_slice(const src *s, const size_t *ord, const hinfo *hi, size_t k, mask *m, int16_t *vals,
                      double *q, double *node, int *idx, double *d2, rtf_error *err) {
  const hinfo *H = hi + k;
  const int nu = m->nu, nv = m->nv;
  const size_t S = slice_size(m);
  const double su = m->su, sv = m->sv, cy = m->cy[k], half = 0.5 * (nv - 1);
  const double qk = fmin(su, sv) / RP_Q;
  for (int j = 0; j < nv; j++)
    for (int i = 0; i < nu; i++) {
      size_t o = (size_t)j * (size_t)nu + (size_t)i;
      node[2 * o] = i * su;
      node[2 * o + 1] = cy + (j - half) * sv;
    }
  pts L = {0}, B = {0};
  int st = RTF_OK, ok = 1;
  /* labelled points: this height's samples */
  size_t npass = 0;
  for (size_t u = H->a; u < H->a + H->n && ok; u++) {
    size_t i = ord[u];
    ok = pts_add(&L, s->px[i], s->py[i], s->lab[i]);
    npass += s->lab[i] != 0;
  }
  /* boundary: the closed curve through the points and their mirror images,
   * densified; between two points the radius about the centre they were
   * bisected from goes linearly with the angle (a circle about it exactly,
   * where a chord would cut inside by its sagitta), or a chord without
   * that centre */
  const double step = 0.125 * fmin(su, sv);
  const int polar = s->bcy && isfinite(s->bcy[k]);
  const double bc = polar ? s->bcy[k] : 0;
  if (H->bn) {
    size_t m2 = 2 * H->bn;
    for (size_t e = 0; e < m2 && ok; e++) {
      /* e < bn: point e; then the mirror images in reverse order */
      size_t i0 = e < H->bn ? H->ba + e : H->ba + (m2 - 1 - e);
      size_t e1 = (e + 1) % m2;
      size_t i1 = e1 < H->bn ? H->ba + e1 : H->ba + (m2 - 1 - e1);
      double x0 = e < H->bn ? s->bx[i0] : -s->bx[i0], y0 = s->by[i0];
      double x1 = e1 < H->bn ? s->bx[i1] : -s->bx[i1], y1 = s->by[i1];
      double len = hypot(x1 - x0, y1 - y0);
      double r0 = hypot(x0, y0 - bc), r1 = hypot(x1, y1 - bc), a0 = atan2(y0 - bc, x0);
      double da = atan2(x0 * (y1 - bc) - (y0 - bc) * x1, x0 * x1 + (y0 - bc) * (y1 - bc));
      int arc = polar && r0 > 0 && r1 > 0 && fabs(da) < 0.5;
      if (arc) len = fmax(len, fmax(r0, r1) * fabs(da));
      size_t steps = (size_t)ceil(len / step);
      if (steps > 100000) steps = 100000;
      for (size_t q2 = 0; q2 < (steps ? steps : 1) && ok; q2++) {
        double f = steps ? (double)q2 / (double)steps : 0;
        if (arc) {
          double a = a0 + f * da, rho = r0 + f * (r1 - r0);
          ok = pts_add(&B, rho * cos(a), bc + rho * sin(a), 0);
        } else
          ok = pts_add(&B, x0 + f * (x1 - x0), y0 + f * (y1 - y0), 0);
      }
      npass++;
    }
  }
  if (!ok) {
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory (height %zu)", k);
    goto done;
  }
  size_t ntraced = B.n;
  int two = !s->one_class || H->bn;
  size_t spass = 0;
  for (size_t i = 0; i < H->n; i++) spass += L.lab[i] != 0;
  if (two && spass > 0 && spass < H->n) {
    /* labels changing between samples: the midpoint to the nearest sample of
     * the other label (with a traced curve: only far from it) */
    double *xy[2] = {NULL, NULL};
    size_t cnt[2] = {0, 0};
    /* the samples only: L's first H->n points */
    for (size_t i = 0; i < H->n; i++) cnt[L.lab[i] != 0]++;
    xy[0] = rtf_malloc_array(2 * cnt[0], sizeof(double));
    xy[1] = rtf_malloc_array(2 * cnt[1], sizeof(double));
    int *ix = rtf_malloc_array(L.n, sizeof *ix);
    double *dd = rtf_malloc_array(L.n, sizeof *dd);
    tree t[2] = {{0}, {0}}, tb = {0};
    pts M = {0};
    if (!xy[0] || !xy[1] || !ix || !dd) ok = 0;
    size_t c2[2] = {0, 0};
    for (size_t i = 0; ok && i < H->n; i++) {
      int l = L.lab[i] != 0;
      xy[l][2 * c2[l]] = L.xy[2 * i], xy[l][2 * c2[l] + 1] = L.xy[2 * i + 1];
      c2[l]++;
    }
    if (ok) ok = tree_build(&t[0], xy[0], cnt[0]) && tree_build(&t[1], xy[1], cnt[1]);
    if (ok && ntraced) ok = tree_build(&tb, B.xy, ntraced);
    for (int l = 0; ok && l < 2; l++) {
      /* samples only (the straddling pairs sit on the curve already) */
      double *qx = xy[l];
      ok = tree_query(&t[1 - l], qx, cnt[l], 1, ix, dd);
      for (size_t i = 0; ok && i < cnt[l]; i++) {
        /* neighbours only (a ring gap of a polar grid is about 2.9
         * spacings): a deep sample's nearest other label says nothing */
        if (!(dd[i] <= 3.5 * 3.5 * H->sp * H->sp)) continue;
        const double *o = xy[1 - l] + 2 * (size_t)ix[i];
        double mx = 0.5 * (qx[2 * i] + o[0]), my = 0.5 * (qx[2 * i + 1] + o[1]);
        if (ntraced) {
          double mq[2] = {mx, my}, db;
          int ib;
          if (!tree_query(&tb, mq, 1, 1, &ib, &db)) ok = 0;
          /* a pair straddling the curve (at most 3.5 spacings long) has
           * its midpoint within 1.75 spacings of it: twice that is clear */
          if (!(sqrt(db) > 3.5 * H->sp)) continue;
        }
        ok = ok && pts_add(&M, mx, my, 0) && pts_add(&M, -mx, my, 0);
      }
    }
    tree_free(&t[0]), tree_free(&t[1]), tree_free(&tb);
    /* only now: tb points into B */
    for (size_t i = 0; ok && i < M.n; i++) ok = pts_add(&B, M.xy[2 * i], M.xy[2 * i + 1], 0);
    pts_free(&M);
    rtf_free(xy[0]), rtf_free(xy[1]), rtf_free(ix), rtf_free(dd);
    if (!ok) {
      st = rtf_error_set(err, RTF_ENOMEM, "nnmask: FLANN could not search height %zu", k);
      goto done;
    }
  }
  /* phi at the nodes */
  double *phi = d2 + S; /* second half of the workspace */
  if (two && B.n && npass > 0) {
    tree tl, tb;
    ok = tree_build(&tl, L.xy, L.n);
    if (ok && !tree_build(&tb, B.xy, B.n)) ok = 0, tree_free(&tl);
    if (ok) {
      ok = tree_query(&tl, node, S, 1, idx, d2);
      for (size_t o = 0; ok && o < S; o++) phi[o] = L.lab[idx[o]] ? 1 : -1;
      if (ok && H->bn) {
        /* Near the traced curve its own side decides (crossings of the
         * closed polygon): a sample on the edge must not (the chords
         * between directions lie up to their sagitta inside it). Farther
         * than a straddling pair's midpoint can lie (3.5 spacings), the
         * nearest sample does, so parts beyond the curve stay. */
        tree tc;
        ok = tree_build(&tc, B.xy, ntraced) && tree_query(&tc, node, S, 1, idx, d2);
        tree_free(&tc);
        for (size_t o = 0; ok && o < S; o++) {
          /* (one-class: no failing sample to say anything, the curve always) */
          if (!s->one_class && !(d2[o] <= 12.25 * H->sp * H->sp)) continue;
          const double x = node[2 * o], y = node[2 * o + 1];
          int in = 0;
          for (size_t e = 0; e < 2 * H->bn; e++) {
            size_t e1 = (e + 1) % (2 * H->bn);
            size_t i0 = e < H->bn ? H->ba + e : H->ba + (2 * H->bn - 1 - e);
            size_t i1 = e1 < H->bn ? H->ba + e1 : H->ba + (2 * H->bn - 1 - e1);
            double xa = e < H->bn ? s->bx[i0] : -s->bx[i0], ya = s->by[i0];
            double xb = e1 < H->bn ? s->bx[i1] : -s->bx[i1], yb = s->by[i1];
            if ((ya > y) != (yb > y) && x < xa + (y - ya) * (xb - xa) / (yb - ya)) in = !in;
          }
          phi[o] = in ? 1 : -1;
        }
      }
      ok = ok && tree_query(&tb, node, S, 1, idx, d2);
      for (size_t o = 0; ok && o < S; o++) phi[o] *= sqrt(d2[o]);
      tree_free(&tl), tree_free(&tb);
    }
  } else if (npass > 0) {
    /* one-class (or nothing failing here): near a passing sample */
    pts P = {0};
    for (size_t i = 0; i < L.n && ok; i++)
      if (L.lab[i]) ok = pts_add(&P, L.xy[2 * i], L.xy[2 * i + 1], 1);
    tree tp;
    ok = ok && tree_build(&tp, P.xy, P.n);
    if (ok) {
      ok = tree_query(&tp, node, S, 1, idx, d2);
      for (size_t o = 0; ok && o < S; o++) phi[o] = s->ocr * H->sp - sqrt(d2[o]);
      tree_free(&tp);
    }
    pts_free(&P);
  } else {
    for (size_t o = 0; o < S; o++) phi[o] = -INFINITY; /* filled from a neighbour */
  }
  if (!ok) {
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: FLANN could not build or search height %zu", k);
    goto done;
  }
  for (size_t o = 0; o < S; o++) {
    double v = phi[o] / qk;
    v = v > 32767 ? 32767 : v < -32767 ? -32767 : v;
    vals[o] = (int16_t)lrint(v);
  }
  *q = qk;
done:
  pts_free(&L), pts_free(&B);
  return st;
}

/* The largest int16 count of nodes the budget leaves for nh slices. */
static size_t node_budget(size_t nh, int one_class) {
  size_t per = one_class ? 2 : 3;
  /* JSON: about 26 bytes a number (17 digits, sign, exponent, comma, an
   * indented line in a model file), 400 for the keys; then 8/3 bytes a node */
  double json = (double)RTF_NNMASK_BYTES - 1024 - 400 - 32.0 * per * (double)nh;
  double mem = (double)RTF_NNMASK_BYTES - sizeof(mask) - (double)nh * (8 * 8 + ROW * 8 + 16) - 64;
  double cells = fmin(json * 3 / 8, mem / 2);
  size_t ns = nh > 1 ? nh : 2;
  return cells > 0 ? (size_t)(cells / (double)ns) : 0;
}

int nnmask_build(const src *s, mask **out, rtf_error *err) {
  const size_t nh = s->nh;
  *out = NULL;
  if (!(s->refuse > 0) || !(s->ocr > 0))
    return rtf_error_set(err, RTF_EINVAL, "nnmask: refuse %g and one-class radius %g must be > 0", s->refuse,
                         s->ocr);
  hinfo *hi = rtf_calloc(nh, sizeof *hi);
  size_t *ord = rtf_malloc_array(s->n ? s->n : 1, sizeof *ord);
  double *nn = NULL;
  int *ix = NULL;
  double *d2 = NULL, *node = NULL;
  mask *m = NULL;
  int st = RTF_OK;
  if (!hi || !ord) {
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory (%zu samples)", s->n);
    goto done;
  }
  /* samples grouped by height (stable) */
  for (size_t i = 0; i < s->n; i++) hi[s->hk[i]].n++;
  for (size_t k = 1; k < nh; k++) hi[k].a = hi[k - 1].a + hi[k - 1].n;
  {
    size_t *fill = rtf_malloc_array(nh, sizeof *fill);
    if (!fill) {
      st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
      goto done;
    }
    for (size_t k = 0; k < nh; k++) fill[k] = hi[k].a;
    for (size_t i = 0; i < s->n; i++) ord[fill[s->hk[i]]++] = i;
    rtf_free(fill);
  }
  for (size_t i = 0; i < s->nb; i++) {
    size_t k = s->bk[i];
    if (hi[k].bn == 0) hi[k].ba = i;
    else if (hi[k].ba + hi[k].bn != i) {
      st = rtf_error_set(err, RTF_EINVAL, "nnmask: boundary point %zu of height %zu is not with the others", i, k);
      goto done;
    }
    hi[k].bn++;
  }
  size_t maxn = 0;
  for (size_t k = 0; k < nh; k++) {
    maxn = hi[k].n > maxn ? hi[k].n : maxn;
    maxn = hi[k].bn > maxn ? hi[k].bn : maxn;
  }
  nn = rtf_malloc_array(maxn + nh + 1, sizeof *nn);
  ix = rtf_malloc_array(2 * (maxn + 1), sizeof *ix);
  d2 = rtf_malloc_array(2 * (maxn + 1), sizeof *d2);
  if (!nn || !ix || !d2) {
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
    goto done;
  }
  /* spacing, passing extent and resolution per height */
  size_t any = 0;
  for (size_t k = 0; k < nh; k++) {
    hinfo *H = hi + k;
    H->xmax = 0, H->y0 = INFINITY, H->y1 = -INFINITY;
    double *xy = rtf_malloc_array(2 * (H->n ? H->n : 1), sizeof *xy);
    if (!xy) {
      st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
      goto done;
    }
    for (size_t u = 0; u < H->n; u++) {
      size_t i = ord[H->a + u];
      xy[2 * u] = s->px[i], xy[2 * u + 1] = s->py[i];
      if (s->lab[i]) {
        H->have = 1;
        H->xmax = fmax(H->xmax, fabs(s->px[i]));
        H->y0 = fmin(H->y0, s->py[i]), H->y1 = fmax(H->y1, s->py[i]);
      }
    }
    if (H->n > 1) {
      tree t;
      int ok = tree_build(&t, xy, H->n) && tree_query(&t, xy, H->n, 2, ix, d2);
      tree_free(&t);
      if (!ok) {
        rtf_free(xy);
        st = rtf_error_set(err, RTF_ENOMEM, "nnmask: FLANN could not build the tree of height %zu", k);
        goto done;
      }
      size_t c = 0;
      for (size_t u = 0; u < H->n; u++)
        if (d2[2 * u + 1] > 0) nn[c++] = sqrt(d2[2 * u + 1]);
      if (c) {
        qsort(nn, c, sizeof *nn, dcmp);
        H->sp = nn[c / 2];
      }
    }
    rtf_free(xy);
    double arc = 0;
    size_t na = 0;
    for (size_t u = 0; u < H->bn; u++) {
      size_t i = H->ba + u;
      H->have = 1;
      H->xmax = fmax(H->xmax, fabs(s->bx[i]));
      H->y0 = fmin(H->y0, s->by[i]), H->y1 = fmax(H->y1, s->by[i]);
      if (u > 0) {
        double d = hypot(s->bx[i] - s->bx[i - 1], s->by[i] - s->by[i - 1]);
        if (d > 0) nn[na++] = d;
      }
    }
    if (na) {
      qsort(nn, na, sizeof *nn, dcmp);
      arc = nn[na / 2];
    }
    H->res = arc > 0 ? arc : H->sp;
    any += H->have;
  }
  if (!any) {
    st = rtf_error_set(err, RTF_EINVAL, "nnmask: no passing sample: an empty mask");
    goto done;
  }
  /* heights with one sample (or coincident ones) borrow the median spacing */
  {
    size_t c = 0;
    for (size_t k = 0; k < nh; k++)
      if (hi[k].sp > 0) nn[c++] = hi[k].sp;
    if (!c) {
      st = rtf_error_set(err, RTF_EINVAL, "nnmask: every height holds a single point; no spacing");
      goto done;
    }
    qsort(nn, c, sizeof *nn, dcmp);
    double fb = nn[c / 2];
    for (size_t k = 0; k < nh; k++) {
      if (!(hi[k].sp > 0)) hi[k].sp = fb;
      if (!(hi[k].res > 0)) hi[k].res = hi[k].sp;
    }
  }
  /* frames: the passing extent widened (by a spacing where only samples
   * bound it: the edge lies up to a spacing beyond the last passing one) */
  /* one frame for all: the largest half width and height */
  double X = 0, Y = 0, res = INFINITY;
  for (size_t k = 0; k < nh; k++) {
    hinfo *H = hi + k;
    if (!H->have) continue;
    double e = H->bn ? 0.01 * fmax(H->xmax, 0.5 * (H->y1 - H->y0)) : H->sp;
    e = fmax(e, 1e-9 * (1 + fabs(H->y0)));
    H->xmax += e, H->y0 -= e, H->y1 += e;
    X = fmax(X, H->xmax), Y = fmax(Y, H->y1 - H->y0);
    res = fmin(res, H->res);
  }
  double need_v = Y / (0.5 * res);
  double aspect = fmin(fmax(X / Y, 0.1), 10);
  /* interior cells wanted (nv - 5 across the height, nu - 3 across the half
   * width), then cut to the budget keeping the aspect */
  double wv = fmin(fmax(need_v, 4), 4000), wu = fmax(wv * aspect, 3);
  size_t budget = node_budget(nh, s->one_class && !s->nb);
  int nu = (int)ceil(wu) + 3, nv = (int)ceil(wv) + 5;
  if ((size_t)nu * (size_t)nv > budget) {
    double f = sqrt((double)budget / ((wu + 3) * (wv + 5)));
    nu = (int)floor(wu * f) + 3, nv = (int)floor(wv * f) + 5;
    while (nu > 6 && nv > 8 && (size_t)nu * (size_t)nv > budget) {
      if ((double)(nu - 3) > aspect * (nv - 5)) nu--;
      else nv--;
    }
  }
  if (nu < 6 || nv < 8 || (size_t)nu * (size_t)nv > budget) {
    st = rtf_error_set(err, RTF_EINVAL,
                       "nnmask: %zu heights leave no room for a grid within %d bytes (at most %zu nodes a "
                       "height)", nh, RTF_NNMASK_BYTES, budget);
    goto done;
  }
  if (!(m = nnmask_alloc(nh, nu, nv))) {
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory (%d x %d grid)", nu, nv);
    goto done;
  }
  m->one_class = s->one_class;
  m->refuse = s->refuse;
  m->one_class_radius = s->ocr;
  memcpy(m->h, s->heights, nh * sizeof *m->h);
  const size_t S = slice_size(m);
  node = rtf_malloc_array(2 * S, sizeof *node);
  rtf_free(ix), rtf_free(d2);
  ix = rtf_malloc_array(S, sizeof *ix);
  d2 = rtf_malloc_array(2 * S, sizeof *d2);
  double *qk = rtf_malloc_array(nh, sizeof *qk);
  if (!node || !ix || !d2 || !qk) {
    rtf_free(qk);
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
    goto done;
  }
  m->su = X / (nu - 3);
  m->sv = Y / (nv - 5);
  for (size_t k = 0; k < nh && !st; k++) {
    hinfo *H = hi + k;
    if (!H->have) continue;
    m->cy[k] = 0.5 * (H->y0 + H->y1);
    st = fill_slice(s, ord, hi, k, m, m->g + k * S, &qk[k], node, ix, d2, err);
  }
  /* empty heights: the nearest non-empty one's frame, all outside */
  for (size_t k = 0; k < nh && !st; k++) {
    if (hi[k].have) continue;
    size_t j = SIZE_MAX;
    for (size_t off = 1; off < nh && j == SIZE_MAX; off++) {
      if (k >= off && hi[k - off].have) j = k - off;
      else if (k + off < nh && hi[k + off].have) j = k + off;
    }
    m->cy[k] = m->cy[j];
    int vmax = 1;
    for (size_t o = 0; o < S; o++) vmax = m->g[j * S + o] > vmax ? m->g[j * S + o] : vmax;
    for (size_t o = 0; o < S; o++) m->g[k * S + o] = (int16_t)-vmax;
  }
  rtf_free(qk);
  if (st) goto done;
  /* refusal radii: as far from the centre as the samples reach, and refuse
   * spacings more */
  for (size_t k = 0; k < nh; k++) {
    double far = 0;
    for (size_t u = 0; u < hi[k].n; u++) {
      size_t i = ord[hi[k].a + u];
      far = fmax(far, hypot(s->px[i], s->py[i] - m->cy[k]));
    }
    for (size_t u = 0; u < hi[k].bn; u++) {
      size_t i = hi[k].ba + u;
      far = fmax(far, hypot(s->bx[i], s->by[i] - m->cy[k]) * (1 + s->straddle));
    }
    m->rr[k] = s->one_class ? INFINITY : far + s->refuse * hi[k].sp;
  }
  nnmask_finish(m);
done:
  rtf_free(hi), rtf_free(ord), rtf_free(nn), rtf_free(ix), rtf_free(d2), rtf_free(node);
  if (st) {
    nnmask_free(m);
    return st;
  }
  *out = m;
  return RTF_OK;
}

int nnmask_fit(const rtf_raypass_samples *s, const rtf_raypass_options *o, void **state, rtf_error *err) {
  int one = s->fail_has_no_position != 0;
  size_t n = 0;
  for (size_t i = 0; i < s->n; i++) n += !one || s->pass[i];
  /* one-class data keep only the passing samples */
  double *xy = rtf_malloc_array(2 * (n ? n : 1), sizeof *xy);
  size_t *hk = rtf_malloc_array(n ? n : 1, sizeof *hk);
  uint8_t *lab = rtf_malloc(n ? n : 1);
  if (!xy || !hk || !lab) {
    rtf_free(xy), rtf_free(hk), rtf_free(lab);
    return rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory (%zu samples)", n);
  }
  size_t j = 0;
  for (size_t i = 0; i < s->n; i++) {
    if (one && !s->pass[i]) continue;
    xy[j] = s->px[i], xy[n + j] = s->py[i], hk[j] = s->height_index[i], lab[j] = s->pass[i] != 0;
    j++;
  }
  src b = {.nh = s->nheights, .heights = s->heights, .n = n, .px = xy, .py = xy + n, .lab = lab, .hk = hk,
           .one_class = one, .refuse = o->mask_refuse, .ocr = o->mask_one_class,
           .straddle = o->boundary_straddle > 0 && o->boundary_straddle < 0.5 ? o->boundary_straddle : 0.002};
  if (s->nboundary && s->bpx && s->bpy && s->bheight_index) {
    b.nb = s->nboundary, b.bx = s->bpx, b.by = s->bpy, b.bk = s->bheight_index, b.bcy = s->bcentre_y;
  }
  mask *m = NULL;
  int st = nnmask_build(&b, &m, err);
  rtf_free(xy), rtf_free(hk), rtf_free(lab);
  if (st) return st;
  *state = m;
  return RTF_OK;
}
