/* evaluate.c: model against lens or data set. Both routes funnel into one
 * accumulator so that their numbers mean the same. Rays are drawn in one
 * order, mapped a block at a time (the model by rtf_model_apply_batch and
 * rtf_model_apply_batch_f, the lens by rtf_tracer_trace_batch: the batched
 * forms the mappers of model.h and mapper.h wrap, kept here for the model's
 * refused status) and accumulated in that order; ray_by_ray maps the same
 * rays one at a time, the reference the blocks are tested against. A
 * held-out set (rtf_eval_heldout) records the lens's side of those blocks
 * once (a bit per drawn ray, the outputs of the passing ones) and replays it
 * through the same loop, drawing the inputs again from the seed: judging on
 * it and tracing anew give the same numbers, to the bit. */
#include "evaluate.h"
#include "alloc.h"

#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "metrics.h"
#include "pbrtview.h"
#include "rng.h"
#include "trace.h"

void rtf_eval_options_default(rtf_eval_options *o) {
  o->rays = 20000;
  o->seed = 1;
  o->wavelength_nm = NAN;
  o->domain_scale = 1;
  o->raypass_only = 0;
  o->pbrt = NULL;
  o->ray_by_ray = 0;
  o->film_distance_mm = o->film_w_mm = o->film_h_mm = o->film_clip_mm = 0;
}

/* The model, or the pbrt view of its file (whose single-precision landing
 * point is then also the float32 one). */
static int eval_apply(const rtf_model *m, const rtf_eval_options *opt, size_t wi, size_t pwi,
                      const rtf_ray *in, rtf_ray *out, rtf_eval_result *res) {
  if (opt && opt->pbrt) {
    int prob = 0, st = rtf_pbrtview_apply(opt->pbrt, pwi, in, out, &prob);
    res->problematic += prob;
    return st;
  }
  return rtf_model_apply(m, wi, in, out);
}

typedef struct acc {
  double pos2, dir2, out2[RTF_OUT_COUNT], f2, opos2;
  rtf_eval_result *r;
} acc;

/* A ray outside the model's fitted box: count it, and the error of a model
 * that passes it where the lens does too. */
static void acc_outside(acc *a, int model_pass, int lens_pass, const rtf_ray *m, const rtf_ray *t) {
  rtf_eval_result *r = a->r;
  r->outside++;
  r->outside_lens_pass += lens_pass != 0;
  r->outside_model_pass += model_pass != 0;
  if (!(model_pass && lens_pass)) return;
  r->outside_both_pass++;
  double p = rtf_metrics_landing_um(m, t);
  a->opos2 += p * p;
  r->outside_position_um.max = fmax(r->outside_position_um.max, p);
}

static void acc_add(acc *a, int model_pass, int lens_pass, int refused, const rtf_ray *m,
                    const rtf_ray *t, const double *f32pos) {
  rtf_eval_result *r = a->r;
  r->rays++;
  rtf_metrics_confusion c = {r->tp, r->fp, r->fn, r->tn};
  rtf_metrics_confusion_add(&c, model_pass, lens_pass);
  r->tp = c.tp, r->fp = c.fp, r->fn = c.fn, r->tn = c.tn;
  if (!model_pass) r->refused += refused;
  if (!(model_pass && lens_pass)) return;
  r->both_pass++;
  double d[3] = {m->o[0] - t->o[0], m->o[1] - t->o[1], m->o[2] - t->o[2]};
  double p = rtf_metrics_landing_um(m, t);
  double ang = rtf_metrics_angle_mrad(m->d, t->d);
  a->pos2 += p * p;
  a->dir2 += ang * ang;
  r->position_um.max = fmax(r->position_um.max, p);
  r->direction_mrad.max = fmax(r->direction_mrad.max, ang);
  double e[RTF_OUT_COUNT] = {1e3 * d[0], 1e3 * d[1], 1e3 * d[2], 1e3 * (m->d[0] - t->d[0]),
                             1e3 * (m->d[1] - t->d[1]), 1e3 * (m->d[2] - t->d[2])};
  for (int k = 0; k < RTF_OUT_COUNT; k++) {
    a->out2[k] += e[k] * e[k];
    r->outputs[k].max = fmax(r->outputs[k].max, fabs(e[k]));
  }
  if (f32pos) {
    rtf_ray f = {{f32pos[0], f32pos[1], f32pos[2]}, {0, 0, 1}};
    double fp = rtf_metrics_landing_um(&f, t);
    a->f2 += fp * fp;
    r->float32_position_um.max = fmax(r->float32_position_um.max, fp);
  }
}

static void acc_finish(acc *a) {
  rtf_eval_result *r = a->r;
  double n = (double)r->both_pass;
  if (n == 0) n = NAN;
  r->position_um.rms = sqrt(a->pos2 / n);
  r->direction_mrad.rms = sqrt(a->dir2 / n);
  for (int k = 0; k < RTF_OUT_COUNT; k++) r->outputs[k].rms = sqrt(a->out2[k] / n);
  r->float32_position_um.rms = sqrt(a->f2 / n);
  r->outside_position_um.rms =
      r->outside_both_pass ? sqrt(a->opos2 / (double)r->outside_both_pass) : NAN;
}

/* The landing position of a ray through the model in single precision:
 * the whole model as rtf_model_apply_batch_f evaluates it (as pbrt-v4 does,
 * every step in float). Where float rounding near an edge turns the ray
 * away although the double model passes it, the position of the
 * single-precision polynomials from the double inputs stands in. */
static void f32_polynomials(const rtf_model *m, size_t wi, const rtf_ray *in, double pos[3]);

/* ws: rtf_model_workspace_size_f(1) floats. */
static void apply_f32(const rtf_model *m, size_t wi, const rtf_ray *in, double pos[3], float *ws) {
  float f[6] = {(float)in->o[0], (float)in->o[1], (float)in->o[2],
                (float)in->d[0], (float)in->d[1], (float)in->d[2]}, g[6];
  uint8_t st;
  rtf_raybatch_f fi = {1, &f[0], &f[1], &f[2], &f[3], &f[4], &f[5]};
  rtf_raybatch_f fo = {1, &g[0], &g[1], &g[2], &g[3], &g[4], &g[5]};
  rtf_model_apply_batch_f(m, wi, &fi, &fo, &st, ws);
  if (st == RTF_MODEL_PASS) {
    for (int k = 0; k < 3; k++) pos[k] = g[k];
    return;
  }
  f32_polynomials(m, wi, in, pos);
}

/* The single-precision polynomials from the double inputs (apply_f32's
 * stand-in where the float model turns the ray away). */
static void f32_polynomials(const rtf_model *m, size_t wi, const rtf_ray *in, double pos[3]) {
  const rtf_model_wl *w = &m->wl[wi];
  double r, dx, dy, ux, uy;
  rtf_model_input(m, in, &r, &dx, &dy, &ux, &uy);
  float fy = (float)r, fdx = (float)dx, fdy = (float)dy;
  float v[RTF_OUT_COUNT];
  float *outs[RTF_OUT_COUNT];
  for (int k = 0; k < RTF_OUT_COUNT; k++) outs[k] = &v[k];
  rtf_polyeval_batch_f(w->ev, 1, &fy, &fdx, &fdy, outs);
  double ox = v[w->slot[RTF_OUT_X]], oy = v[w->slot[RTF_OUT_Y]];
  double oz = w->slot[RTF_OUT_Z] >= 0 ? v[w->slot[RTF_OUT_Z]] : m->planeoffsetoutput;
  rtf_model_rotate_back(ux, uy, ox, oy, &pos[0], &pos[1]);
  pos[2] = m->thickness + oz;
}

/* A block of rays to judge: inputs, the model's and the truth's outputs,
 * statuses, and the workspaces of the batched model in both precisions. */
enum { EB = RTF_MAPPER_BATCH };
typedef struct eblock {
  size_t n;
  rtf_raybatch in, mo, to;
  uint8_t ms[EB], ts[EB], outside[EB];
  double f32[EB][3];
  double *ws, *dmem;
  float *fin[6], *fout[6], *wsf, *fmem;
} eblock;

static void eblock_free(eblock *b) {
  rtf_free(b->dmem);
  rtf_free(b->fmem);
}

static int eblock_init(eblock *b, rtf_error *err) {
  memset(b, 0, sizeof *b);
  size_t nd = 18 * (size_t)EB + rtf_model_workspace_size(EB), nf = 12 * (size_t)EB + rtf_model_workspace_size_f(EB);
  b->dmem = rtf_malloc_array(nd, sizeof(double));
  b->fmem = rtf_malloc_array(nf, sizeof(float));
  if (!b->dmem || !b->fmem) {
    eblock_free(b);
    return rtf_error_set(err, RTF_ENOMEM, "eval: out of memory for a block of rays");
  }
  double *p = b->dmem;
  rtf_raybatch *rb[3] = {&b->in, &b->mo, &b->to};
  for (int k = 0; k < 3; k++) {
    double **f[6] = {&rb[k]->ox, &rb[k]->oy, &rb[k]->oz, &rb[k]->dx, &rb[k]->dy, &rb[k]->dz};
    for (int c = 0; c < 6; c++, p += EB) *f[c] = p;
  }
  b->ws = p;
  float *q = b->fmem;
  for (int c = 0; c < 6; c++, q += EB) b->fin[c] = q;
  for (int c = 0; c < 6; c++, q += EB) b->fout[c] = q;
  b->wsf = q;
  return RTF_OK;
}

static rtf_ray ray_at(const rtf_raybatch *r, size_t j) {
  return (rtf_ray){{r->ox[j], r->oy[j], r->oz[j]}, {r->dx[j], r->dy[j], r->dz[j]}};
}

static void ray_put(rtf_raybatch *r, size_t j, const rtf_ray *v) {
  r->ox[j] = v->o[0], r->oy[j] = v->o[1], r->oz[j] = v->o[2];
  r->dx[j] = v->d[0], r->dy[j] = v->d[1], r->dz[j] = v->d[2];
}

/* The model's statuses and outputs for the block: the pbrt view and
 * ray_by_ray one ray at a time, else rtf_model_apply_batch. */
static void eblock_model(eblock *b, const rtf_model *m, const rtf_eval_options *opt, size_t wi, size_t pwi,
                         rtf_eval_result *res) {
  b->in.n = b->mo.n = b->n;
  if ((opt && opt->pbrt) || (opt && opt->ray_by_ray)) {
    for (size_t j = 0; j < b->n; j++) {
      rtf_ray in = ray_at(&b->in, j), out;
      b->ms[j] = (uint8_t)eval_apply(m, opt, wi, pwi, &in, &out, res);
      if (b->ms[j] == RTF_MODEL_PASS) ray_put(&b->mo, j, &out);
    }
    return;
  }
  rtf_model_apply_batch(m, wi, &b->in, &b->mo, b->ms, b->ws);
}

/* Single-precision landing points of the rays the model and the truth both
 * pass (lens_pass[j]): the pbrt view's own (already in float), or the model
 * in float, batched unless ray_by_ray (apply_f32's rules either way). */
static void eblock_f32(eblock *b, const rtf_model *m, const rtf_eval_options *opt, size_t wi,
                       const uint8_t *lens_pass) {
  size_t idx[EB], k = 0;
  for (size_t j = 0; j < b->n; j++) {
    if (!(b->ms[j] == RTF_MODEL_PASS && lens_pass[j])) continue;
    if (opt && opt->pbrt) {
      b->f32[j][0] = b->mo.ox[j], b->f32[j][1] = b->mo.oy[j], b->f32[j][2] = b->mo.oz[j];
    } else if (opt && opt->ray_by_ray) {
      rtf_ray in = ray_at(&b->in, j);
      apply_f32(m, wi, &in, b->f32[j], b->wsf);
    } else {
      const double *src[6] = {b->in.ox, b->in.oy, b->in.oz, b->in.dx, b->in.dy, b->in.dz};
      for (int c = 0; c < 6; c++) b->fin[c][k] = (float)src[c][j];
      idx[k++] = j;
    }
  }
  if (k == 0) return;
  uint8_t st[EB];
  rtf_raybatch_f fi = {k, b->fin[0], b->fin[1], b->fin[2], b->fin[3], b->fin[4], b->fin[5]};
  rtf_raybatch_f fo = {k, b->fout[0], b->fout[1], b->fout[2], b->fout[3], b->fout[4], b->fout[5]};
  rtf_model_apply_batch_f(m, wi, &fi, &fo, st, b->wsf);
  for (size_t i = 0; i < k; i++) {
    size_t j = idx[i];
    if (st[i] == RTF_MODEL_PASS) {
      for (int c = 0; c < 3; c++) b->f32[j][c] = b->fout[c][i];
    } else {
      rtf_ray in = ray_at(&b->in, j);
      f32_polynomials(m, wi, &in, b->f32[j]);
    }
  }
}

static int output_of(const rtf_model *m, const rtf_lens *lens, rtf_output *o) {
  json_t *os = m->extension ? json_object_get(m->extension, "output_surface") : NULL;
  const char *kind = os ? json_string_value(json_object_get(os, "kind")) : NULL;
  o->kind = RTF_OUTPUT_PLANE;
  o->z_mm = lens->thickness + m->planeoffsetoutput;
  o->radius_mm = 0;
  if (kind && !strcmp(kind, "sphere")) {
    o->kind = RTF_OUTPUT_SPHERE;
    o->radius_mm = json_number_value(json_object_get(os, "radius_mm"));
    o->z_mm = lens->thickness + json_number_value(json_object_get(os, "centre_mm"));
    return o->radius_mm > 0 ? RTF_OK : RTF_EINVAL;
  }
  if (kind && !strcmp(kind, "front")) o->kind = RTF_OUTPUT_FRONT;
  return RTF_OK;
}

/* What the held-out rays of a judge against a lens depend on: the lens, the
 * sampling options, and of the model only the wavelength it is traced at,
 * its output surface, its input plane and the box (or, from a film, the
 * input disc) the rays are drawn over. Its thickness, its polynomials, its
 * ray-pass function, raypass_only and the pbrt view act on the model's side
 * alone and are not part of it. */
typedef struct heldout_key {
  double wl;            /* the wavelength traced at, nm */
  rtf_output out;       /* where the exact rays end */
  double zin;           /* the input plane */
  int film;
  double box[5];        /* sampled: max height, dx, dy intervals (from a film
                           only box[0], the input disc's radius) */
  size_t rays;
  uint64_t seed;
  double scale;
  int ray_by_ray;
  double film_distance_mm, film_w_mm, film_h_mm, film_clip_mm;
} heldout_key;

struct rtf_eval_heldout {
  const rtf_lens *lens;
  heldout_key key;
  int stored;       /* 0: the rays are traced again at every judge */
  size_t drawn;     /* rays drawn, in order */
  size_t npass;     /* of them, the lens passes */
  uint8_t *pass;    /* bit i: drawn ray i passes the lens */
  double *to;       /* 6 per passing ray, in order: its exact output */
  size_t cap_pass, cap_to; /* bytes of pass, doubles of to */
  size_t bytes;     /* what the set holds */
  double seconds;   /* tracing it */
};

/* Bitwise equality (a NaN equals itself, 0 differs from -0: either may
 * draw other rays). */
static int same_bits(double a, double b) { return memcmp(&a, &b, sizeof a) == 0; }

/* The first field in which two keys differ, or NULL. */
static const char *key_differs(const heldout_key *a, const heldout_key *b) {
  if (!same_bits(a->wl, b->wl)) return "wavelength";
  if (a->out.kind != b->out.kind || !same_bits(a->out.z_mm, b->out.z_mm) ||
      !same_bits(a->out.radius_mm, b->out.radius_mm))
    return "output surface";
  if (!same_bits(a->zin, b->zin)) return "input plane";
  if (a->film != b->film) return "film";
  for (int i = 0; i < 5; i++)
    if (!same_bits(a->box[i], b->box[i])) return a->film ? "input disc" : "sampled domain";
  if (a->rays != b->rays) return "rays";
  if (a->seed != b->seed) return "seed";
  if (!same_bits(a->scale, b->scale)) return "domain scale";
  if (a->ray_by_ray != b->ray_by_ray) return "ray_by_ray";
  if (!same_bits(a->film_distance_mm, b->film_distance_mm) || !same_bits(a->film_w_mm, b->film_w_mm) ||
      !same_bits(a->film_h_mm, b->film_h_mm) || !same_bits(a->film_clip_mm, b->film_clip_mm))
    return "film geometry";
  return NULL;
}

/* The model's side of one judge: its wavelength indices and the fitted box
 * (rays outside it are counted apart). */
typedef struct judge_ctx {
  size_t wi, pwi;
  rtf_model_domain d;
} judge_ctx;

/* Check the options against the model as rtf_eval_lens always has (in that
 * order, with those messages) and derive the key and the model's side. */
static int heldout_prepare(const rtf_model *m, const rtf_lens *lens, const rtf_eval_options *opt, heldout_key *k,
                           judge_ctx *j, rtf_error *err) {
  memset(k, 0, sizeof *k);
  memset(j, 0, sizeof *j);
  if (m->nwl == 0) return rtf_error_set(err, RTF_EINVAL, "eval: model has no wavelength");
  const double S = opt->domain_scale;
  if (!(S >= 1) || !isfinite(S))
    return rtf_error_set(err, RTF_EINVAL, "eval: domain scale %g must be at least 1", S);
  j->wi = isnan(opt->wavelength_nm) ? 0 : rtf_model_wavelength_index(m, opt->wavelength_nm);
  k->wl = m->wl[j->wi].wavelength_nm;
  j->pwi = opt->pbrt ? rtf_pbrtview_wavelength_index(opt->pbrt, k->wl) : 0;
  if (output_of(m, lens, &k->out))
    return rtf_error_set(err, RTF_EINVAL, "eval: the model's output sphere is malformed");
  k->film = opt->film_w_mm > 0 || opt->film_h_mm > 0;
  k->zin = -m->planeoffsetinput;
  if (k->film) {
    if (!(opt->film_w_mm > 0 && opt->film_h_mm > 0 && isfinite(opt->film_w_mm) && isfinite(opt->film_h_mm)))
      return rtf_error_set(err, RTF_EINVAL, "eval: film %g x %g mm must be positive", opt->film_w_mm,
                           opt->film_h_mm);
    if (!(isfinite(opt->film_distance_mm) && -opt->film_distance_mm < k->zin))
      return rtf_error_set(err, RTF_EINVAL, "eval: film distance %g mm must lie behind the input plane (%g mm "
                           "behind the sensor-side vertex)", opt->film_distance_mm, -k->zin);
    if (!(opt->film_clip_mm >= 0))
      return rtf_error_set(err, RTF_EINVAL, "eval: film clip radius %g mm must be >= 0", opt->film_clip_mm);
    if (S != 1) return rtf_error_set(err, RTF_EINVAL, "eval: rays from a film take no domain scale (%g)", S);
  }
  /* The domain to sample: the model's, or (files from other software) a
   * generous box found from the lens: heights up to the largest semi-aperture
   * at the sensor side, directions up to 0.9 in each component. */
  rtf_model_domain d = m->domain;
  if (isnan(d.max_height)) d.max_height = lens->surf[lens->nsurf - 1].semi_aperture;
  if (isnan(d.dx[0]) || isnan(d.dx[1])) {
    d.dx[0] = -0.9;
    d.dx[1] = 0.9;
  }
  if (isnan(d.dy[0]) || isnan(d.dy[1])) {
    d.dy[0] = -0.9;
    d.dy[1] = 0.9;
  }
  j->d = d;
  if (k->film) {
    k->box[0] = d.max_height;
  } else {
    /* The fitted box d, and the sampled box: S times as wide about d's
     * centre (heights from 0). */
    k->box[0] = S * d.max_height;
    const double *lo[2] = {d.dx, d.dy};
    for (int v = 0; v < 2; v++) {
      double c = 0.5 * (lo[v][0] + lo[v][1]), w = 0.5 * (lo[v][1] - lo[v][0]);
      k->box[1 + 2 * v] = c - S * w;
      k->box[2 + 2 * v] = c + S * w;
    }
  }
  k->rays = opt->rays;
  k->seed = opt->seed;
  k->scale = S;
  k->ray_by_ray = opt->ray_by_ray != 0;
  if (k->film) {
    k->film_distance_mm = opt->film_distance_mm;
    k->film_w_mm = opt->film_w_mm;
    k->film_h_mm = opt->film_h_mm;
    k->film_clip_mm = opt->film_clip_mm;
  }
  return RTF_OK;
}

/* Room for one more block in a set being recorded (within the bound that
 * rtf_eval_heldout_new checked before tracing). Errors: RTF_ENOMEM. */
static int heldout_room(rtf_eval_heldout *h, rtf_error *err) {
  size_t need_pass = (h->drawn + EB + 7) / 8, need_to = 6 * (h->npass + EB);
  if (need_pass > h->cap_pass) {
    size_t c = h->cap_pass ? 2 * h->cap_pass : 4096;
    while (c < need_pass) c *= 2;
    uint8_t *p = rtf_realloc(h->pass, c);
    if (!p) return rtf_error_set(err, RTF_ENOMEM, "eval: out of memory for %zu held-out rays", h->drawn + EB);
    memset(p + h->cap_pass, 0, c - h->cap_pass);
    h->pass = p, h->cap_pass = c;
  }
  if (need_to > h->cap_to) {
    size_t c = h->cap_to ? 2 * h->cap_to : 6 * 1024;
    while (c < need_to) c *= 2;
    double *p = rtf_realloc(h->to, c * sizeof(double));
    if (!p) return rtf_error_set(err, RTF_ENOMEM, "eval: out of memory for %zu held-out rays", h->npass + EB);
    h->to = p, h->cap_to = c;
  }
  return RTF_OK;
}

/* Where a held-out block's exact outputs come from: the tracer `tr` (then
 * recorded into `rec` if given), or the recorded set `play`, read at its
 * cursors (drawn rays, passing rays). */
typedef struct heldout_source {
  rtf_tracer *tr;
  rtf_eval_heldout *rec;
  const rtf_eval_heldout *play;
  size_t cur_pass, cur_to;
} heldout_source;

/* The model judged on the held-out rays: m as given, `use` the one applied
 * (m, or m without its domain check), the results into res. */
typedef struct heldout_model {
  const rtf_model *m, *use;
  const rtf_lens *lens;
  rtf_eval_result *res;
} heldout_model;

/* The next block of held-out rays from g, in one order for a key: from a
 * film (points rejected beyond the clip, then a point of the input disc,
 * uniform by area) or from the fitted box, up to EB rays (and within
 * `left` rays from the box). With a domain d, each ray's outside flag: out
 * of the fitted box in the frame the model rotates the ray to. */
static void heldout_draw(const heldout_key *k, rtf_rng *g, const rtf_model_domain *d, size_t left, eblock *b) {
  const int film = k->film;
  const double maxh = k->box[0];
  const double clip2 = k->film_clip_mm > 0 ? k->film_clip_mm * k->film_clip_mm : INFINITY;
  b->n = 0;
  while (b->n < EB && (film || b->n < left)) {
    if (film) {
      double fx = k->film_w_mm * (rtf_rng_uniform(g) - 0.5), fy = k->film_h_mm * (rtf_rng_uniform(g) - 0.5);
      double px = maxh * (2 * rtf_rng_uniform(g) - 1), py = maxh * (2 * rtf_rng_uniform(g) - 1);
      if (!(fx * fx + fy * fy <= clip2) || !(px * px + py * py <= maxh * maxh)) continue;
      double vx = px - fx, vy = py - fy, vz = k->zin + k->film_distance_mm, l = sqrt(vx * vx + vy * vy + vz * vz);
      rtf_ray in = {{px, py, k->zin}, {vx / l, vy / l, vz / l}};
      if (d) {
        double r = hypot(px, py), ux = r > 0 ? px / r : 1, uy = r > 0 ? py / r : 0;
        double rdx = in.d[0] * uy - in.d[1] * ux, rdy = in.d[0] * ux + in.d[1] * uy;
        b->outside[b->n] = r > d->max_height || rdx < d->dx[0] || rdx > d->dx[1] || rdy < d->dy[0] || rdy > d->dy[1];
      }
      ray_put(&b->in, b->n++, &in);
      continue;
    }
    double h = k->box[0] * rtf_rng_uniform(g);
    double dx = k->box[1] + (k->box[2] - k->box[1]) * rtf_rng_uniform(g);
    double dy = k->box[3] + (k->box[4] - k->box[3]) * rtf_rng_uniform(g);
    double q = 1 - dx * dx - dy * dy;
    if (!(q > 0)) continue; /* not a direction: draw again (deterministic for a seed) */
    rtf_ray in = {{0, h, k->zin}, {dx, dy, sqrt(q)}};
    if (d) b->outside[b->n] = h > d->max_height || dx < d->dx[0] || dx > d->dx[1] || dy < d->dy[0] || dy > d->dy[1];
    ray_put(&b->in, b->n++, &in);
  }
  b->in.n = b->to.n = b->n;
}

/* The exact outputs of block b and which rays the lens passes, from the
 * source: replayed, or traced (and recorded). Errors: RTF_ENOMEM. */
static int heldout_exact(const heldout_key *k, heldout_source *src, eblock *b, uint8_t *lens_pass, rtf_error *err) {
  if (src->play) {
    const rtf_eval_heldout *play = src->play;
    for (size_t i = 0; i < b->n; i++, src->cur_pass++) {
      lens_pass[i] = (play->pass[src->cur_pass >> 3] >> (src->cur_pass & 7)) & 1;
      if (lens_pass[i]) {
        const double *t = play->to + 6 * src->cur_to++;
        b->to.ox[i] = t[0], b->to.oy[i] = t[1], b->to.oz[i] = t[2];
        b->to.dx[i] = t[3], b->to.dy[i] = t[4], b->to.dz[i] = t[5];
      } else {
        b->to.ox[i] = b->to.oy[i] = b->to.oz[i] = b->to.dx[i] = b->to.dy[i] = b->to.dz[i] = 0;
      }
    }
    return RTF_OK;
  }
  if (k->ray_by_ray)
    for (size_t i = 0; i < b->n; i++) {
      rtf_ray in = ray_at(&b->in, i), to;
      b->ts[i] = (uint8_t)rtf_tracer_trace(src->tr, &in, &to, NULL);
      ray_put(&b->to, i, &to);
    }
  else
    rtf_tracer_trace_batch(src->tr, &b->in, &b->to, b->ts, NULL);
  for (size_t i = 0; i < b->n; i++) lens_pass[i] = b->ts[i] == RTF_RAY_PASS;
  rtf_eval_heldout *rec = src->rec;
  if (!rec) return RTF_OK;
  int st = heldout_room(rec, err);
  if (st) return st;
  for (size_t i = 0; i < b->n; i++, rec->drawn++) {
    if (!lens_pass[i]) continue;
    rec->pass[rec->drawn >> 3] |= (uint8_t)(1u << (rec->drawn & 7));
    double *t = rec->to + 6 * rec->npass++;
    t[0] = b->to.ox[i], t[1] = b->to.oy[i], t[2] = b->to.oz[i];
    t[3] = b->to.dx[i], t[4] = b->to.dy[i], t[5] = b->to.dz[i];
  }
  return RTF_OK;
}

/* The held-out rays, drawn in one order and a block at a time, their exact
 * outputs from src; with a model (hm), judged block by block into its
 * results. One loop for tracing, recording and replaying, so that every
 * way of judging sees the same rays in the same blocks. Errors:
 * RTF_ENOMEM. */
static int heldout_loop(const heldout_key *k, const rtf_eval_options *opt, heldout_source *src,
                        const heldout_model *hm, const judge_ctx *j, rtf_error *err) {
  eblock b;
  int st = eblock_init(&b, err);
  if (st) return st;
  rtf_rng g;
  rtf_rng_seed(&g, k->seed, 0);
  const rtf_model *const m = hm ? hm->m : NULL;
  acc a = {.r = hm ? hm->res : NULL};
  const int film = k->film;
  /* From a film most rays miss the lens (a phone lens passes a beam of a
   * tenth of a millimetre from each film point): there `rays` counts the
   * rays the lens passes, blocks are drawn whole until that many have, and
   * at most 1000 times as many are drawn in all. */
  size_t drawn = 0;
  for (size_t done = 0; done < k->rays && drawn < 1000 * k->rays; done += film ? 0 : b.n) {
    heldout_draw(k, &g, m ? &j->d : NULL, k->rays - done, &b);
    /* The lens first (traced, or as recorded), then the model on the rays
     * kept (the pbrt view counts its problematic rays as it maps them). */
    uint8_t lens_pass[EB];
    if ((st = heldout_exact(k, src, &b, lens_pass, err))) break;
    drawn += b.n;
    if (film) {
      /* Only as many of the block as make up `rays` passing ones. */
      size_t keep = 0;
      while (keep < b.n && done < k->rays) done += lens_pass[keep++];
      b.n = keep;
    }
    if (!m) continue;
    eblock_model(&b, hm->use, opt, j->wi, j->pwi, hm->res);
    eblock_f32(&b, m, opt, j->wi, lens_pass);
    for (size_t i = 0; i < b.n; i++) {
      rtf_ray mo = ray_at(&b.mo, i), to = ray_at(&b.to, i);
      /* Output z counts from each one's own scene-side vertex (a model's
       * thickness may be rounded: 75.67388 for 75.674 in the paper's file). */
      to.o[2] += m->thickness - hm->lens->thickness;
      int ms = b.ms[i];
      acc_add(&a, ms == RTF_MODEL_PASS, lens_pass[i], ms == RTF_MODEL_REFUSED, &mo, &to, b.f32[i]);
      if (b.outside[i]) acc_outside(&a, ms == RTF_MODEL_PASS, lens_pass[i], &mo, &to);
    }
  }
  if (m && !st) acc_finish(&a);
  eblock_free(&b);
  return st;
}

static double heldout_now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int rtf_eval_heldout_new(const rtf_model *m, const rtf_lens *lens, const rtf_eval_options *opt, size_t max_bytes,
                         rtf_eval_heldout **out, rtf_error *err) {
  *out = NULL;
  rtf_eval_options def;
  if (!opt) {
    rtf_eval_options_default(&def);
    opt = &def;
  }
  if (!max_bytes) max_bytes = RTF_EVAL_HELDOUT_MAX_BYTES;
  heldout_key k;
  judge_ctx j;
  int st = heldout_prepare(m, lens, opt, &k, &j, err);
  if (st) return st;
  rtf_eval_heldout *h = rtf_calloc(1, sizeof *h);
  if (!h) return rtf_error_set(err, RTF_ENOMEM, "eval: out of memory for a held-out set");
  h->lens = lens;
  h->key = k;
  /* Stored only if its bound fits: one bit per ray drawn (from a film at
   * most 1000 times `rays`, and a block more) and six doubles per passing
   * ray (at most `rays` and a block). Beyond it, the set keeps its key
   * alone and every judge traces the rays again, as rtf_eval_lens did. */
  size_t most_drawn = k.rays <= SIZE_MAX / 1000 - EB ? (k.film ? 1000 : 1) * k.rays + EB : SIZE_MAX;
  size_t most_pass = k.rays <= SIZE_MAX / 64 - EB ? k.rays + EB : SIZE_MAX / 64;
  size_t bound_bits = most_drawn / 8 + 1, bound_to = 6 * sizeof(double) * most_pass;
  if (bound_bits > max_bytes || bound_to > max_bytes - bound_bits) {
    *out = h;
    return RTF_OK;
  }
  double t0 = heldout_now();
  rtf_tracer *tr;
  if ((st = rtf_tracer_new(lens, k.wl, &k.out, &tr, err))) {
    rtf_free(h);
    return st;
  }
  heldout_source src = {.tr = tr, .rec = h};
  st = heldout_loop(&k, opt, &src, NULL, &j, err);
  rtf_tracer_free(tr);
  if (st) {
    rtf_eval_heldout_free(h);
    return st;
  }
  h->stored = 1;
  h->bytes = (h->drawn + 7) / 8 + 6 * h->npass * sizeof(double);
  h->seconds = heldout_now() - t0;
  *out = h;
  return RTF_OK;
}

void rtf_eval_heldout_free(rtf_eval_heldout *h) {
  if (!h) return;
  rtf_free(h->pass);
  rtf_free(h->to);
  rtf_free(h);
}

int rtf_eval_heldout_matches(const rtf_eval_heldout *h, const rtf_model *m, const rtf_lens *lens,
                             const rtf_eval_options *opt) {
  rtf_eval_options def;
  if (!opt) {
    rtf_eval_options_default(&def);
    opt = &def;
  }
  heldout_key k;
  judge_ctx j;
  if (!h || lens != h->lens || heldout_prepare(m, lens, opt, &k, &j, NULL)) return 0;
  return key_differs(&k, &h->key) == NULL;
}

void rtf_eval_heldout_info(const rtf_eval_heldout *h, rtf_eval_heldout_stats *s) {
  memset(s, 0, sizeof *s);
  if (!h) return;
  s->stored = h->stored;
  s->drawn = h->drawn;
  s->passing = h->npass;
  s->bytes = h->bytes;
  s->seconds = h->seconds;
}

int rtf_eval_heldout_judge(const rtf_eval_heldout *h, const rtf_model *m, const rtf_eval_options *opt,
                           rtf_eval_result *res, rtf_error *err) {
  rtf_eval_options def;
  if (!opt) {
    rtf_eval_options_default(&def);
    opt = &def;
  }
  memset(res, 0, sizeof *res);
  if (!h) return rtf_error_set(err, RTF_EINVAL, "eval: no held-out set to judge on");
  heldout_key k;
  judge_ctx j;
  int st = heldout_prepare(m, h->lens, opt, &k, &j, err);
  if (st) return st;
  const char *what = key_differs(&k, &h->key);
  if (what)
    return rtf_error_set(err, RTF_EINVAL, "eval: the held-out set was drawn for another %s than model %s with "
                         "these options asks for: build one for it", what, m->name ? m->name : "(unnamed)");
  /* Without its domain check the model is a shallow copy with unknown
   * bounds (it only reads them). */
  rtf_model open = *m;
  const rtf_model *use = m;
  if (opt->raypass_only) {
    open.domain.max_height = open.domain.dx[0] = open.domain.dx[1] = NAN;
    open.domain.dy[0] = open.domain.dy[1] = NAN;
    use = &open;
  }
  const heldout_model hm = {.m = m, .use = use, .lens = h->lens, .res = res};
  if (h->stored) {
    heldout_source src = {.play = h};
    return heldout_loop(&k, opt, &src, &hm, &j, err);
  }
  heldout_source src = {0};
  if ((st = rtf_tracer_new(h->lens, k.wl, &k.out, &src.tr, err))) return st;
  st = heldout_loop(&k, opt, &src, &hm, &j, err);
  rtf_tracer_free(src.tr);
  return st;
}

int rtf_eval_lens(const rtf_model *m, const rtf_lens *lens, const rtf_eval_options *opt,
                  rtf_eval_result *res, rtf_error *err) {
  memset(res, 0, sizeof *res);
  /* One judge: a set that stores nothing (a bound of one byte), so the
   * rays are drawn and traced once, while the model is judged on them. */
  rtf_eval_heldout *h;
  int st = rtf_eval_heldout_new(m, lens, opt, 1, &h, err);
  if (st) return st;
  st = rtf_eval_heldout_judge(h, m, opt, res, err);
  rtf_eval_heldout_free(h);
  return st;
}

int rtf_eval_rays(const rtf_model *m, const rtf_raydata *rd, const rtf_eval_options *opt,
                  rtf_eval_result *res, rtf_error *err) {
  memset(res, 0, sizeof *res);
  if (m->nwl == 0) return rtf_error_set(err, RTF_EINVAL, "eval: model has no wavelength");
  double want = opt && !isnan(opt->wavelength_nm) ? opt->wavelength_nm : rd->wavelength_nm;
  size_t wi = isnan(want) ? 0 : rtf_model_wavelength_index(m, want);
  const struct rtf_pbrtview *pv = opt ? opt->pbrt : NULL;
  size_t pwi = pv ? rtf_pbrtview_wavelength_index(pv, m->wl[wi].wavelength_nm) : 0;
  eblock b;
  int st = eblock_init(&b, err);
  if (st) return st;
  acc a = {.r = res};
  size_t idx[EB];
  for (size_t i = 0; i < rd->n;) {
    b.n = 0;
    for (; i < rd->n && b.n < EB; i++) {
      /* Failed rays without a direction (Zemax dumps) cannot be put to the
       * model: only the passing ones are judged, and the counts show it
       * (tn = fp = 0). */
      if (!rd->pass[i] && !rd->failed_have_input) continue;
      rtf_ray in = ray_at(&rd->in, i);
      idx[b.n] = i;
      ray_put(&b.in, b.n++, &in);
    }
    eblock_model(&b, m, opt, wi, pwi, res);
    uint8_t lens_pass[EB];
    for (size_t j = 0; j < b.n; j++) lens_pass[j] = rd->pass[idx[j]] != 0;
    eblock_f32(&b, m, opt, wi, lens_pass);
    for (size_t j = 0; j < b.n; j++) {
      /* Data-set outputs are measured from the scene-side vertex: move them
       * to the model's lens coordinates. */
      rtf_ray mo = ray_at(&b.mo, j), to = ray_at(&rd->out, idx[j]);
      to.o[2] += m->thickness;
      int ms = b.ms[j];
      acc_add(&a, ms == RTF_MODEL_PASS, lens_pass[j], ms == RTF_MODEL_REFUSED, &mo, &to, b.f32[j]);
    }
  }
  eblock_free(&b);
  acc_finish(&a);
  if (res->rays == 0) return rtf_error_set(err, RTF_EINVAL, "eval: the data set has no ray to judge");
  return RTF_OK;
}

size_t rtf_eval_lens_warnings(const rtf_model *m, const rtf_lens *L, char (*msgs)[RTF_ERROR_MSG_MAX],
                              size_t max) {
  size_t k = 0;
  double d = fabs(m->thickness - L->thickness);
  double tol = fmax(RTF_EVAL_THICKNESS_TOL_MM, RTF_EVAL_THICKNESS_TOL_REL * L->thickness);
  if (d > tol && k < max)
    snprintf(msgs[k++], RTF_ERROR_MSG_MAX,
             "model %s has thickness %.6g mm but lens %s is %.6g mm thick (%.3g mm apart): the "
             "model was made from another lens, and its errors against this one are the lens's, "
             "not the fit's",
             m->name, m->thickness, L->path ? L->path : L->name, L->thickness, d);
  return k;
}
