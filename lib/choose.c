/* choose.c: the cheapest model that meets a pixel tolerance on a given sensor.
 * Invariant: every candidate is judged on the same data set, the same exact
 * ESFs and the same held-out rays, so comparing their costs is fair and the
 * choice is repeatable (costs are operation counts, never timings). */
#include "choose.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <jansson.h>

#include "alloc.h"
#include "build.h"
#include "esf.h"
#include "evaluate.h"
#include "mapper.h"
#include "metrics.h"
#include "probe_impl.h"
#include "trace.h"

#define NLEVELS 3
static const double levels[NLEVELS] = {0.1, 0.5, 0.9};
/* Seeds every ESF is computed at: the options' seed and two others. */
#define NSEEDS 3
static uint64_t seed_of(const rtf_choose_options *o, int j) { return o->seed + 1000003 * (uint64_t)j; }

/* Sparse budgets per output tried when none are given. */
static const size_t default_budgets[] = {5, 10, 15, 20, 30, 40, 60, 80, 100, 120, 160};

void rtf_choose_options_default(rtf_choose_options *o) {
  memset(o, 0, sizeof *o);
  o->budgets = default_budgets;
  o->nbudgets = sizeof default_budgets / sizeof *default_budgets;
  o->tolerance_px = 0.25;
  o->distances[0] = 1000;
  o->ndistances = 1;
  o->film_distance_mm = NAN;
  o->off_axis = 0.7;
  o->max_dense_degree = 15;
  o->max_dictionary_degree = 21;
  rtf_recipe_default(&o->base);
  static const rtf_select_method *const ols[] = {&rtf_select_ols};
  static const rtf_raypass_method *const automatic[] = {&rtf_raypass_auto};
  o->selectors = ols;
  o->nselectors = 1;
  o->raypass = automatic;
  o->nraypass = 1;
  o->rays_per_pixel = 2000;
  o->max_rays_per_pixel = 512000;
  o->esf_points = 101;
  o->eval_rays = 20000;
  rtf_raydata_plan_default(&o->plan);
  o->plan.heights = 31;
  o->plan.rings = 16;
  o->seed = 1;
}

void rtf_choose_result_free(rtf_choose_result *res) {
  if (!res) return;
  rtf_free(res->cand);
  memset(res, 0, sizeof *res);
}

static double now_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

typedef struct chooser {
  const rtf_lens *lens;
  const rtf_choose_options *o;
  rtf_choose_log_fn log;
  void *user;
  rtf_tracer *tr;
  rtf_raydata *rd;
  rtf_boundary *bd;             /* the pupil boundary bisected at the data set's heights */
  /* --raypass auto, resolved once: the ray-pass fit reads the data set and
   * the boundary alone, never the polynomial, so every candidate would make
   * the same choice; the first makes it, the rest reuse the method and
   * carry its record (raytransfer.fit.raypass_auto). */
  const rtf_raypass_method *auto_method;
  json_t *auto_json;
  double film, hd;
  size_t nesf;                  /* ESF curves: distances x {on, off axis} */
  rtf_esf_opts esf[2 * RTF_CHOOSE_MAX_DISTANCES];
  double *pos[2 * RTF_CHOOSE_MAX_DISTANCES];
  /* The exact curves' crossings of the levels at each of NSEEDS seeds. */
  double cross[NSEEDS][2 * RTF_CHOOSE_MAX_DISTANCES][NLEVELS];
  double *buf;
  size_t npos;
  double floor_px;              /* seed-to-seed spread of the exact curves' points */
  size_t rays;                  /* ESF rays per pixel judged at now */
  double noise_px;              /* the largest judge noise a verdict rested on */
  int unjudged;                 /* the ESF could not be made quiet enough: stop */
  /* The positions judged per curve: a few either side of each crossing of
   * the exact curve, where alone the 10/50/90 % points are decided, so that
   * many rays per pixel stay affordable. */
  double *wpos[2 * RTF_CHOOSE_MAX_DISTANCES]; /* npos each */
  size_t nw[2 * RTF_CHOOSE_MAX_DISTANCES];
  double disc_z, disc_r;        /* where the ESF rays are aimed */
  double aim_c[2 * RTF_CHOOSE_MAX_DISTANCES][2], aim_r[2 * RTF_CHOOSE_MAX_DISTANCES];
  /* The held-out rays from the sensor, traced once (evaluate.h): every
   * candidate is fitted to the one data set, so all share its planes, output
   * surface, wavelength and fitted height, and judge() draws them again only
   * for a candidate that does not (rtf_eval_heldout_matches), never judging
   * one on rays drawn for another. */
  rtf_eval_heldout *heldout;
  size_t heldout_builds;
  double heldout_seconds;
} chooser;

static void logf_(const chooser *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void logf_(const chooser *c, const char *fmt, ...) {
  if (!c->log) return;
  char line[512];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(line, sizeof line, fmt, ap);
  va_end(ap);
  c->log(c->user, line);
}

/* The largest semi-aperture of the lens: rays that pass cross the vertex
 * and input planes within it, widened by a film height, which bounds the
 * squares the probes below search generously. */
static double widest_aperture(const rtf_lens *L) {
  double R = 0;
  for (size_t i = 0; i < L->nsurf; i++) R = fmax(R, L->surf[i].semi_aperture);
  return R;
}

/* The beam from film height h through the plane z, searched on the square
 * [-R, R]^2 (probe_impl.h) through the exact lens's batched trace. Errors:
 * RTF_ENOMEM. */
static int film_beam(const chooser *c, double h, double z, double R, const rtf_beam_opts *o, rtf_beam *beam,
                     rtf_error *err) {
  rtf_mapper m;
  rtf_tracer_mapper(c->tr, &m);
  rtf_mapblock bl;
  int st = rtf_mapblock_init(&bl, &m, err);
  if (st) return rtf_error_prefix(err, st, "choose");
  const double film[3] = {0, h, -c->film};
  st = rtf_beam_search(&bl, film, z, R, o, beam, err);
  rtf_mapblock_free(&bl);
  return st ? rtf_error_prefix(err, st, "choose") : RTF_OK;
}

/* The largest input-plane height a ray from the sensor reaches (*hin): aim
 * rays from film points at the sensor's corner (and nearer the axis) at a
 * grid over the input plane, keep those the lens passes. A 96 x 96 grid,
 * refined eightfold for a film point whose beam it barely sees (under 16
 * cells: a phone lens's beam of about 0.1 mm at its rear element is
 * narrower than the coarse cell, whose few hits then understate how far
 * the beam reaches), over the whole square where it sees none. */
static int input_height(const chooser *c, double input_z, double *hin, rtf_error *err) {
  const double R = 1.5 * widest_aperture(c->lens) + c->hd;
  const rtf_beam_opts o = {96, 16, 1, 1, 0, NULL};
  double best = 0;
  for (int f = 0; f < 3; f++) {
    rtf_beam beam;
    int st = film_beam(c, c->hd * (f == 0 ? 1 : f == 1 ? 0.5 : 0), input_z, R, &o, &beam, err);
    if (st) return st;
    best = fmax(best, beam.rmax);
  }
  *hin = best;
  return RTF_OK;
}

/* Where a curve sampled at n window positions crosses `level`: NAN unless
 * it does so strictly inside the window (a crossing outside it lies at
 * least a position spacing from the exact one). */
static double window_crossing(size_t n, const double *pos, const double *v, double level) {
  if (n < 2 || !(v[0] < level)) return NAN;
  double x = rtf_metrics_crossing(n, pos, v, level);
  return x > pos[0] && x <= pos[n - 1] ? x : NAN;
}

/* The windows: for each level, the exact curve's bracketing positions, one
 * more either side, and every position within 1.5 tolerances of the
 * crossing (sorted, without repeats). A model's crossing outside its window
 * counts as no crossing (an infinite shift), so the window must reach beyond
 * the tolerance: a sharp lens's ESF (the inverse telephoto's: positions
 * 0.025 px apart at 2 um pixels) would otherwise fail every model whose
 * points move by more than a few hundredths of a pixel. */
static int make_windows(chooser *c, size_t k, const double *v) {
  size_t n = c->npos, m = 0;
  double reach = 1.5 * c->o->tolerance_px * c->esf[k].pixel_mm;
  unsigned char *f = rtf_calloc(n, 1);
  if (!f) return 1;
  for (int l = 0; l < NLEVELS; l++) {
    size_t i = 0;
    while (i < n && !(v[i] >= levels[l])) i++;
    double x = c->pos[k][i < n ? i : n - 1];
    for (size_t j = 0; j < n; j++)
      if ((j + 2 >= i && j <= i + 1) || fabs(c->pos[k][j] - x) <= reach) f[j] = 1;
  }
  for (size_t j = 0; j < n; j++)
    if (f[j]) c->wpos[k][m++] = c->pos[k][j];
  c->nw[k] = m;
  rtf_free(f);
  return 0;
}

/* The exact ESFs at `rays` rays per pixel and NSEEDS seeds: their crossings,
 * and how far those move from seed to seed (floor_px, for the log: the
 * judge compares model and lens on the same random numbers, whose
 * difference is far quieter than either curve). */
static int measure_reference(chooser *c, const rtf_mapper *m, size_t rays, rtf_error *err) {
  const rtf_choose_options *o = c->o;
  c->floor_px = 0;
  c->rays = rays;
  for (size_t k = 0; k < c->nesf; k++) {
    rtf_esf_opts *e = &c->esf[k];
    e->rays_per_pixel = rays;
    for (int j = 0; j < NSEEDS; j++) {
      rtf_esf_opts e2 = *e;
      e2.seed = seed_of(o, j);
      int st = rtf_esf_disc(m, &e2, c->disc_z, c->aim_c[k], c->aim_r[k], c->wpos[k], c->nw[k], c->buf, err);
      if (st) return rtf_error_prefix(err, st, "choose: exact lens ESF");
      for (int l = 0; l < NLEVELS; l++) {
        double x = window_crossing(c->nw[k], c->wpos[k], c->buf, levels[l]);
        c->cross[j][k][l] = x;
        if (j) {
          double d = fabs(x - c->cross[0][k][l]) / e->pixel_mm;
          c->floor_px = isnan(d) ? INFINITY : fmax(c->floor_px, d);
        }
      }
    }
  }
  logf_(c, "exact ESFs at %zu rays per pixel: their points move by up to %.3g px from seed to seed", rays,
        c->floor_px);
  return RTF_OK;
}

/* Does any ray from film height h pass the lens (*passes)? A 64 x 64 grid
 * toward a square on the sensor-side vertex plane that holds every passing
 * ray, and where it sees nothing a grid eight times finer: a lens whose
 * beam there is narrower than the coarse cell (a phone lens's, about 0.1 mm
 * at a 3 mm rear element) would otherwise look dark. */
static int film_point_passes(const chooser *c, double h, int *passes, rtf_error *err) {
  const rtf_beam_opts o = {64, 1, 1, 1, 1, NULL};
  rtf_beam beam;
  int st = film_beam(c, h, 0, 1.5 * widest_aperture(c->lens) + h, &o, &beam, err);
  *passes = !st && beam.hits > 0;
  return st;
}

/* The image circle's radius on the film (*r, mm): the largest film height
 * from which some ray passes, bisected below `hd` to 1e-4 of it; hd itself
 * when light reaches it, 0 when not even the axis sees any. */
static int image_circle(const chooser *c, double hd, double *r, rtf_error *err) {
  int lit, st;
  *r = hd;
  if ((st = film_point_passes(c, hd, &lit, err)) || lit) return st;
  *r = 0;
  if ((st = film_point_passes(c, 0, &lit, err)) || !lit) return st;
  double lo = 0, hi = hd;
  while (hi - lo > 1e-4 * hd) {
    double mid = 0.5 * (lo + hi);
    if ((st = film_point_passes(c, mid, &lit, err))) return st;
    if (lit) lo = mid;
    else hi = mid;
  }
  *r = lo;
  return RTF_OK;
}

static int make_reference(chooser *c, rtf_error *err) {
  const rtf_choose_options *o = c->o;
  rtf_mapper m;
  rtf_tracer_mapper(c->tr, &m);
  c->npos = o->esf_points;
  /* The ESF rays aim at a disc on the input plane that holds every ray the
   * data set saw pass (its input directions from its input heights), so
   * exact lens and model meet the same rays and the model is asked only
   * where it was fitted; per curve, only the part of it where the exact
   * lens passes rays from the profile's film points (rtf_esf_aim). */
  c->disc_z = -o->plan.input_offset_mm;
  c->disc_r = 1.02 * c->rd->plan.max_height_mm;
  c->buf = rtf_malloc_array(c->npos, sizeof(double));
  if (!c->buf) return rtf_error_set(err, RTF_ENOMEM, "choose: out of memory");
  for (size_t d = 0; d < o->ndistances; d++)
    for (int f = 0; f < 2; f++) {
      size_t k = c->nesf++;
      rtf_esf_opts *e = &c->esf[k];
      rtf_esf_opts_default(e);
      e->film_distance_mm = c->film;
      e->object_z_mm = c->lens->thickness + o->distances[d];
      e->field_height_mm = f ? o->off_axis * c->hd : 0;
      e->orientation = 'x'; /* across the field: the edge's image stays at x = 0, so
                               a model's distortion cannot hide in the edge position */
      e->rays_per_pixel = o->rays_per_pixel;
      e->seed = o->seed;
      double hw;
      int st = rtf_esf_half_width(&m, e, &hw, err);
      if (st) return rtf_error_prefix(err, st, "choose: exact lens at %g mm, field %g mm", o->distances[d],
                                      e->field_height_mm);
      e->pixel_mm = 1e-3 * o->pixel_um;
      if (!(c->pos[k] = rtf_malloc_array(c->npos, sizeof(double))) ||
          !(c->wpos[k] = rtf_malloc_array(c->npos, sizeof(double))))
        return rtf_error_set(err, RTF_ENOMEM, "choose: out of memory");
      for (size_t i = 0; i < c->npos; i++) c->pos[k][i] = -hw + 2 * hw * (double)i / (double)(c->npos - 1);
      if ((st = rtf_esf_aim(&m, e, c->disc_z, c->disc_r, hw, c->aim_c[k], &c->aim_r[k], err)))
        return rtf_error_prefix(err, st, "choose: exact lens ESF");
      /* The whole curve once, to find where it crosses the levels. */
      if ((st = rtf_esf_disc(&m, e, c->disc_z, c->aim_c[k], c->aim_r[k], c->pos[k], c->npos, c->buf, err)))
        return rtf_error_prefix(err, st, "choose: exact lens ESF");
      if (make_windows(c, k, c->buf)) return rtf_error_set(err, RTF_ENOMEM, "choose: out of memory");
    }
  /* Judged at the options' rays per pixel to start with; judge() raises
   * them when a verdict would rest on a noisier metric than a quarter of
   * the tolerance. */
  return measure_reference(c, &m, o->rays_per_pixel, err);
}

/* Judge a fitted model as candidate `cand` (whose recipe, fit time and
 * costs the caller has set): held-out position RMS against the exact lens
 * and the worst ESF point shift, in pixels. */
static int judge(chooser *c, const rtf_model *m, rtf_choose_candidate *cand, rtf_error *err) {
  const rtf_choose_options *o = c->o;
  double t0 = now_s();
  cand->ops_per_ray = rtf_model_ops_per_ray(m, 0);
  cand->size_bytes = rtf_model_size_bytes(m);
  rtf_eval_options eo;
  rtf_eval_options_default(&eo);
  eo.rays = o->eval_rays;
  eo.seed = o->seed;
  /* Held-out rays from the sensor (clipped to the image circle) through the
   * input disc: what a renderer with this sensor asks the model for. */
  eo.film_distance_mm = c->film;
  eo.film_w_mm = o->sensor_w_mm;
  eo.film_h_mm = o->sensor_h_mm;
  eo.film_clip_mm = c->hd;
  rtf_eval_result ev;
  int st;
  if (!c->heldout || !rtf_eval_heldout_matches(c->heldout, m, c->lens, &eo)) {
    rtf_eval_heldout_free(c->heldout);
    c->heldout = NULL;
    if ((st = rtf_eval_heldout_new(m, c->lens, &eo, 0, &c->heldout, err))) return st;
    rtf_eval_heldout_stats hs;
    rtf_eval_heldout_info(c->heldout, &hs);
    c->heldout_seconds += hs.seconds;
    if (hs.stored)
      logf_(c, "held-out rays from the sensor: %zu of %zu drawn pass the lens, traced %s for the candidates "
            "that share them (%.2f s, %.2f MB kept)", hs.passing, hs.drawn, c->heldout_builds ? "again" : "once",
            hs.seconds, hs.bytes / 1048576.0);
    else
      logf_(c, "held-out rays from the sensor: %zu would take more than the %zu MB a set may keep; traced "
            "again for every candidate", o->eval_rays, (size_t)(RTF_EVAL_HELDOUT_MAX_BYTES >> 20));
    c->heldout_builds++;
  }
  if ((st = rtf_eval_heldout_judge(c->heldout, m, &eo, &ev, err))) return st;
  double px = 1e-3 * o->pixel_um;
  cand->pos_rms_px = ev.position_um.rms / o->pixel_um;
  rtf_model_mapper_ctx mc = {m, 0};
  rtf_mapper mm;
  rtf_model_mapper(&mc, &mm);
  /* The ESF shift on common random numbers: model and lens see the same
   * rays at each seed. Its noise is how far the signed shifts move between
   * seeds; a verdict that rests on the ESF (position within the tolerance,
   * shift not beyond it by more than its noise) is made only once that
   * noise is at most a quarter of the tolerance: until then the rays per
   * pixel are raised fourfold, the exact curves remeasured, and the model
   * judged again. */
  for (;;) {
    double worst = 0, noise = 0, d0[2 * RTF_CHOOSE_MAX_DISTANCES][NLEVELS];
    for (int j = 0; j < NSEEDS && isfinite(worst); j++)
      for (size_t k = 0; k < c->nesf; k++) {
        rtf_esf_opts e = c->esf[k];
        e.seed = seed_of(o, j);
        rtf_error ignored;
        if (rtf_esf_disc(&mm, &e, c->disc_z, c->aim_c[k], c->aim_r[k], c->wpos[k], c->nw[k], c->buf, &ignored)) {
          worst = INFINITY; /* no ESF through the model at all */
          break;
        }
        for (int l = 0; l < NLEVELS; l++) {
          double x = window_crossing(c->nw[k], c->wpos[k], c->buf, levels[l]);
          double d = (x - c->cross[j][k][l]) / px;
          if (isnan(d)) {
            worst = INFINITY;
            break;
          }
          if (j == 0) {
            d0[k][l] = d;
            worst = fmax(worst, fabs(d));
          } else
            noise = fmax(noise, fabs(d - d0[k][l]));
        }
        if (!isfinite(worst)) break;
      }
    cand->esf_shift_px = worst;
    cand->esf_noise_px = isfinite(worst) ? noise : NAN;
    int decided = !isfinite(worst) || cand->pos_rms_px > o->tolerance_px || worst - noise > o->tolerance_px ||
                  noise <= 0.25 * o->tolerance_px;
    if (decided) {
      /* the verdicts that rested on the ESF's precision */
      if (isfinite(worst) && cand->pos_rms_px <= o->tolerance_px && !(worst - noise > o->tolerance_px))
        c->noise_px = fmax(c->noise_px, noise);
      break;
    }
    if (c->rays > o->max_rays_per_pixel / 4)
      return c->unjudged = 1, rtf_error_set(err, RTF_ERANGE,
                           "choose: the ESF shift's sampling noise (%.3g px at %zu rays per pixel, common random "
                           "numbers) stays above a quarter of the %g px tolerance, and %zu rays per pixel is the "
                           "most tried (--max-rays-per-pixel); no model can be judged",
                           noise, c->rays, o->tolerance_px, o->max_rays_per_pixel);
    logf_(c, "ESF shift %.3g px with noise %.3g px (more than a quarter of the tolerance): %zu rays per pixel",
          worst, noise, 4 * c->rays);
    rtf_mapper lm;
    rtf_tracer_mapper(c->tr, &lm);
    int st = measure_reference(c, &lm, 4 * c->rays, err);
    if (st) return st;
  }
  cand->esf_rays_per_pixel = c->rays;
  cand->passes = cand->pos_rms_px <= o->tolerance_px && cand->esf_shift_px <= o->tolerance_px;
  cand->judge_seconds = now_s() - t0;
  char lab[128];
  rtf_recipe_label(&cand->recipe, lab, sizeof lab);
  logf_(c, "%s: %zu ops per ray, position RMS %.3g px, worst ESF point shift %.3g px: %s (fit %.2f s, judged "
        "in %.2f s)", lab, cand->ops_per_ray, cand->pos_rms_px, cand->esf_shift_px,
        cand->passes ? "meets the tolerance" : "too coarse", cand->fit_seconds, cand->judge_seconds);
  return RTF_OK;
}

/* Fit and judge one candidate; *model is kept when keep is set. */
static int try_one(chooser *c, const rtf_recipe *job, rtf_choose_candidate *cand, rtf_model **keep,
                   rtf_error *err) {
  rtf_build_options bo;
  int st = rtf_recipe_check(job, err);
  if (st) return st;
  rtf_recipe_build_options(job, &bo);
  /* Model choice ranks poor fits too (a dense degree 1
   * is a point of the curve, not an error); their data already end on the
   * surface chosen for the lens (outsurf.h), or the one the user named,
   * which is kept (as in a sweep). */
  bo.check_fit = 0;
  bo.output_auto = 0;
  bo.direction_report = 0; /* candidates are judged on held-out rays (build.h) */
  bo.boundary = c->bd;
  int resolved = bo.raypass == &rtf_raypass_auto && c->auto_method;
  if (resolved) bo.raypass = c->auto_method;
  const rtf_raydata *sets[1] = {c->rd};
  rtf_model *m;
  rtf_build_report rep;
  memset(cand, 0, sizeof *cand);
  cand->recipe = *job;
  double t0 = now_s();
  if ((st = rtf_build_model(sets, 1, &bo, &m, &rep, err))) return st;
  json_t *fit = json_object_get(m->extension, "fit");
  if (job->raypass == &rtf_raypass_auto && !c->auto_method && m->wl[0].raypass) {
    c->auto_method = rtf_raypass_method_of(m->wl[0].raypass);
    c->auto_json = json_deep_copy(json_object_get(fit, "raypass_auto"));
    logf_(c, "ray-pass auto chose %s (the same for every candidate: it depends on the data alone)",
          rtf_raypass_method_name(m->wl[0].raypass));
  } else if (resolved && c->auto_json && json_is_object(fit) &&
             json_object_set(fit, "raypass_auto", c->auto_json)) {
    rtf_model_free(m);
    return rtf_error_set(err, RTF_ENOMEM, "choose: out of memory");
  }
  cand->fit_seconds = now_s() - t0;
  if (!job->sparse) cand->recipe.terms = rep.nterms[RTF_OUT_X];
  if ((st = judge(c, m, cand, err))) {
    rtf_model_free(m);
    return st;
  }
  if (keep) *keep = m;
  else rtf_model_free(m);
  return RTF_OK;
}

/* The sparse budgets of one selector from one greedy path per output
 * (rtf_build_sparse_path): the selection to budget b is the start of the
 * selection to any larger one, so each budget costs one least-squares
 * solution instead of a whole fit. Held-out stopping is off on that path
 * (holdout-every=0 in the candidates' recipes): a budget means its terms,
 * and the judging rays are held out anyway. */
typedef struct path_state {
  chooser *c;
  const rtf_recipe *job;          /* the selector's recipe; terms set per budget */
  rtf_choose_candidate *cand;     /* the array */
  size_t *ncand, *chosen;
  rtf_model **best;
  double t0;
  int st;                         /* a failure inside the callback */
  int stopped;                    /* the callback ended the path: nothing cheaper can come */
  rtf_error *err;
} path_state;

/* The provenance rtf_build_model writes and the path leaves out: which
 * ray-pass function, what it was fitted to and auto's record. */
static int path_provenance(const chooser *c, const rtf_recipe *job, rtf_model *m) {
  json_t *fit = json_object_get(m->extension, "fit");
  if (!json_is_object(fit)) return 1;
  int bad = 0;
  const rtf_raypass *rp = m->wl[0].raypass;
  bad |= json_object_set_new(fit, "raypass", json_string(rp ? rtf_raypass_method_name(rp) : "none"));
  if (rp) {
    bad |= json_object_set_new(fit, "raypass_boundary", json_string(c->bd->traced ? "traced" : "estimated"));
    if (c->bd->traced) bad |= json_object_set_new(fit, "raypass_boundary_tolerance", json_real(c->bd->tolerance));
    if (job->raypass == &rtf_raypass_auto && c->auto_json)
      bad |= json_object_set(fit, "raypass_auto", c->auto_json);
  }
  bad |= json_object_set_new(fit, "holdout_every", json_integer(0));
  return bad;
}

/* A copy of a model, through its JSON (what is saved is what is kept). */
static int model_copy(const rtf_model *m, rtf_model **out, rtf_error *err) {
  json_t *root;
  int st = rtf_model_to_json(m, &root, err);
  if (st) return st;
  char *text = json_dumps(root, JSON_COMPACT | JSON_REAL_PRECISION(17));
  json_decref(root);
  if (!text) return rtf_error_set(err, RTF_ENOMEM, "choose: out of memory");
  st = rtf_model_parse(text, strlen(text), "choose", out, err);
  free(text);
  return st;
}

static int on_budget(void *user, size_t budget, const rtf_model *model, const rtf_build_report *rep) {
  path_state *p = user;
  chooser *c = p->c;
  rtf_choose_candidate *k = &p->cand[*p->ncand];
  memset(k, 0, sizeof *k);
  k->recipe = *p->job;
  k->recipe.terms = budget;
  double t = now_s();
  k->fit_seconds = t - p->t0;
  (void)rep;
  rtf_model *m = (rtf_model *)model; /* borrowed; its provenance completed in place */
  if (path_provenance(c, p->job, m)) {
    p->st = rtf_error_set(p->err, RTF_ENOMEM, "choose: out of memory");
    return 1;
  }
  if ((p->st = judge(c, m, k, p->err))) return 1;
  p->t0 = now_s();
  ++*p->ncand;
  int cheaper = !*p->best || k->ops_per_ray < p->cand[*p->chosen].ops_per_ray;
  if (k->passes && cheaper) {
    rtf_model *copy;
    if ((p->st = model_copy(m, &copy, p->err))) return 1;
    rtf_model_free(*p->best);
    *p->best = copy;
    *p->chosen = *p->ncand - 1;
    return p->stopped = 1;
  }
  return p->stopped = !cheaper;
}

/* Why no candidate met the tolerance, as plainly as the candidates show it.
 * The position RMS in um does not depend on the pixel, so the pixel pitch at
 * which the best one would do is said too. A position RMS that falls by
 * less than half from the second-dearest to the dearest candidate of a kind
 * (dense, or one selector's budgets) has stopped falling: the lens's mapping
 * over this field is then beyond these polynomials, and more terms will not
 * reach the tolerance. */
static int explain_none(const rtf_choose_options *o, const rtf_choose_candidate *cand, size_t n, rtf_error *err) {
  size_t ip = n, is = n;
  for (size_t i = 0; i < n; i++) {
    if (ip == n || cand[i].pos_rms_px < cand[ip].pos_rms_px) ip = i;
    if (is == n || cand[i].esf_shift_px < cand[is].esf_shift_px) is = i;
  }
  if (ip == n)
    return rtf_error_set(err, RTF_ERANGE, "choose: no model meets %g px on %g um pixels: no candidate could be fitted",
                         o->tolerance_px, o->pixel_um);
  const double tol = o->tolerance_px, pum = o->pixel_um;
  char lp[128], ls[128];
  rtf_recipe_label(&cand[ip].recipe, lp, sizeof lp);
  rtf_recipe_label(&cand[is].recipe, ls, sizeof ls);
  double bp = cand[ip].pos_rms_px, bs = cand[is].esf_shift_px;
  if (bp > tol) {
    /* the dearest two of the best candidate's kind */
    const rtf_choose_candidate *a = NULL, *b = NULL;
    for (size_t i = 0; i < n; i++) {
      const rtf_recipe *r = &cand[i].recipe, *q = &cand[ip].recipe;
      if (r->sparse != q->sparse || r->selector != q->selector || r->raypass != q->raypass ||
          (r->sparse && r->dictionary_degree != q->dictionary_degree))
        continue;
      if (!b || cand[i].ops_per_ray > b->ops_per_ray) a = b, b = &cand[i];
      else if (!a || cand[i].ops_per_ray > a->ops_per_ray) a = &cand[i];
    }
    /* At the rate of the last step, how many more such steps to the tolerance. */
    double rate = a && b ? b->pos_rms_px / a->pos_rms_px : NAN;
    double steps = rate < 1 ? log(tol / bp) / log(rate) : INFINITY;
    char esf[192];
    if (isfinite(bs)) snprintf(esf, sizeof esf, "best ESF point shift %.3g px, %s", bs, ls);
    else snprintf(esf, sizeof esf, "no model's ESF crossed the levels near the exact one's");
    if (a && b && steps > 3) {
      char la[128], lb[128];
      rtf_recipe_label(&a->recipe, la, sizeof la);
      rtf_recipe_label(&b->recipe, lb, sizeof lb);
      char how[96];
      if (isfinite(steps) && steps <= 30) snprintf(how, sizeof how, "falls too slowly to get there, %.0f more such steps", steps);
      else snprintf(how, sizeof how, "stops falling");
      /* A sparse plateau below the largest dictionary degree may be the
       * dictionary's. */
      char dict[160] = "";
      if (b->recipe.sparse && b->recipe.dictionary_degree > o->base.dictionary_degree)
        snprintf(dict, sizeof dict, ", not even over a dictionary raised from degree %d to %d",
                 o->base.dictionary_degree, b->recipe.dictionary_degree);
      else if (b->recipe.sparse && b->recipe.dictionary_degree < RTF_POLY_MAX_DEGREE)
        snprintf(dict, sizeof dict, " (a --max-degree above %d may)", b->recipe.dictionary_degree);
      /* Held-out error that grows with the terms: they fit the data set's
       * own samples, not the lens (too few heights or rings for them). */
      if (rate > 1.05)
        return rtf_error_set(err, RTF_ERANGE,
                             "choose: no model meets %g px on %g um pixels: the position RMS rises with more terms "
                             "(%s %.3g px, %s %.3g px; best %.3g px = %.3g um%s): they fit the data set's samples, "
                             "not the lens, so a data set of more --heights and --rings may reach it; pixels of "
                             "%.3g um or more would (%s)",
                             tol, pum, la, a->pos_rms_px, lb, b->pos_rms_px, bp, bp * pum, dict, bp * pum / tol, esf);
      return rtf_error_set(err, RTF_ERANGE,
                           "choose: no model meets %g px on %g um pixels: the position RMS %s (%s %.3g px, %s "
                           "%.3g px; best %.3g px = %.3g um): the lens's rays over this field are beyond these "
                           "polynomials, more terms will not do%s; pixels of %.3g um or more would (%s)",
                           tol, pum, how, la, a->pos_rms_px, lb, b->pos_rms_px, bp, bp * pum, dict, bp * pum / tol,
                           esf);
    }
    return rtf_error_set(err, RTF_ERANGE,
                         "choose: no model meets %g px on %g um pixels: the best position RMS was %.3g px (%.3g um, "
                         "%s), still falling with more terms: a larger --max-dense or --terms may reach it, pixels "
                         "of %.3g um or more would (%s)",
                         tol, pum, bp, bp * pum, lp, bp * pum / tol, esf);
  }
  /* The positions met it; the ESF did not, for any candidate. */
  double low = INFINITY;
  for (size_t i = 0; i < n; i++)
    if (cand[i].pos_rms_px <= tol) low = fmin(low, cand[i].esf_shift_px);
  if (!isfinite(low))
    return rtf_error_set(err, RTF_ERANGE,
                         "choose: no model meets %g px on %g um pixels: the position RMS did (%.3g px, %s), but "
                         "the ESF of those models does not reach its 10/50/90 %% levels within 1.5 tolerances of "
                         "the exact ESF's: the ray-pass function's edge moves them (another --raypass may do)",
                         tol, pum, bp, lp);
  return rtf_error_set(err, RTF_ERANGE,
                       "choose: no model meets %g px on %g um pixels: the position RMS did (%.3g px, %s), but the "
                       "ESF point shift of those models stays at %.3g px or more: the ray-pass function's edge "
                       "moves the 10/90 %% points (another --raypass may do), or pixels of %.3g um or more would",
                       tol, pum, bp, lp, low, low * pum / tol);
}

/* The sparse candidates of one ray-pass method over the dictionary of
 * `base`: each selector's budgets from cheap to dear, stopping at the first
 * that passes or that costs no less than the best so far. */
static int try_sparse(chooser *c, const rtf_recipe *base, const rtf_raypass_method *rp, const size_t *budgets,
                      size_t nb, rtf_choose_candidate *cand, size_t *ncand, size_t *chosen, rtf_model **best,
                      rtf_error *err) {
  const rtf_choose_options *o = c->o;
  int st;
  for (size_t sel = 0; sel < o->nselectors; sel++) {
    rtf_recipe job;
    rtf_recipe_sparse(base, o->selectors[sel], budgets[nb - 1], &job);
    job.raypass = rp;
    /* One greedy path for all budgets, unless the recipe stops on a
     * tolerance (then each budget is its own fit) or auto is not resolved
     * yet (its record comes from a whole fit). */
    if (nb && !(job.tol_position_um > 0) && !(job.tol_direction_mrad > 0) &&
        (job.raypass != &rtf_raypass_auto || c->auto_method)) {
      job.holdout_every = 0;
      if ((st = rtf_recipe_check(&job, err))) return st;
      rtf_build_options bo;
      rtf_recipe_build_options(&job, &bo);
      bo.check_fit = 0;
      bo.output_auto = 0;
      bo.direction_report = 0;
      bo.boundary = c->bd;
      if (bo.raypass == &rtf_raypass_auto) bo.raypass = c->auto_method;
      path_state ps = {c, &job, cand, ncand, chosen, best, now_s(), RTF_OK, 0, err};
      st = rtf_build_sparse_path(c->rd, &bo, budgets, nb, on_budget, &ps, err);
      if (ps.st) return ps.st;
      if (st && ps.stopped) st = RTF_OK; /* "stopped by the caller" */
      if (st) return st;
      continue;
    }
    for (size_t b = 0; b < nb; b++) {
      rtf_recipe_sparse(base, o->selectors[sel], budgets[b], &job);
      job.raypass = rp;
      rtf_model *m = NULL;
      if ((st = try_one(c, &job, &cand[*ncand], &m, err))) return st;
      rtf_choose_candidate *k = &cand[(*ncand)++];
      int cheaper = !*best || k->ops_per_ray < cand[*chosen].ops_per_ray;
      if (k->passes && cheaper) {
        rtf_model_free(*best);
        *best = m;
        *chosen = *ncand - 1;
        break;
      }
      rtf_model_free(m);
      if (!cheaper) break;
    }
  }
  return RTF_OK;
}

/* Did the position RMS of the sparse candidates over a dictionary of degree
 * `deg` stop falling above the tolerance: no candidate within it, and from
 * the second-dearest to the dearest budget of a selector it fell by less
 * than half (explain_none's rule)? */
static int sparse_plateau(const rtf_choose_options *o, const rtf_choose_candidate *cand, size_t n, int deg) {
  for (size_t i = 0; i < n; i++)
    if (cand[i].pos_rms_px <= o->tolerance_px) return 0; /* the ESF limits, not the terms */
  for (size_t sel = 0; sel < o->nselectors; sel++) {
    const rtf_choose_candidate *a = NULL, *b = NULL;
    for (size_t i = 0; i < n; i++) {
      const rtf_recipe *r = &cand[i].recipe;
      if (!r->sparse || r->selector != o->selectors[sel] || r->dictionary_degree != deg) continue;
      if (!b || cand[i].ops_per_ray > b->ops_per_ray) a = b, b = &cand[i];
      else if (!a || cand[i].ops_per_ray > a->ops_per_ray) a = &cand[i];
    }
    if (a && b && b->pos_rms_px > 0.5 * a->pos_rms_px) return 1;
  }
  return 0;
}

int rtf_choose_model(const rtf_lens *lens, const rtf_choose_options *o, rtf_choose_log_fn log,
                     void *user, rtf_model **model, rtf_choose_result *res, rtf_error *err) {
  *model = NULL;
  memset(res, 0, sizeof *res);
  if (!(o->sensor_w_mm > 0) || !(o->sensor_h_mm > 0) || !(o->pixel_um > 0) || !(o->tolerance_px > 0))
    return rtf_error_set(err, RTF_EINVAL, "choose: sensor %g x %g mm, pixel %g um, tolerance %g px must be positive",
                         o->sensor_w_mm, o->sensor_h_mm, o->pixel_um, o->tolerance_px);
  if (o->ndistances < 1 || o->ndistances > RTF_CHOOSE_MAX_DISTANCES)
    return rtf_error_set(err, RTF_EINVAL, "choose: %zu distances (1..%d)", o->ndistances, RTF_CHOOSE_MAX_DISTANCES);
  if (o->esf_points < 5 || o->max_dense_degree < 1 || o->max_dense_degree > RTF_POLY_MAX_DEGREE)
    return rtf_error_set(err, RTF_EINVAL, "choose: %zu ESF points, dense degrees up to %d", o->esf_points,
                         o->max_dense_degree);
  const size_t *budgets = o->budgets ? o->budgets : default_budgets;
  size_t nb = o->budgets ? o->nbudgets : sizeof default_budgets / sizeof *default_budgets;
  if (!o->nselectors) nb = 0;
  if (!o->nraypass) return rtf_error_set(err, RTF_EINVAL, "choose: no ray-pass method to try");
  /* What all candidates share must hold before any is fitted. */
  rtf_recipe shared;
  rtf_recipe_dense(&o->base, 1, &shared);
  int st = rtf_recipe_check(&shared, err);
  if (st) return st;
  chooser c;
  memset(&c, 0, sizeof c);
  c.lens = lens;
  c.o = o;
  c.log = log;
  c.user = user;
  c.hd = 0.5 * hypot(o->sensor_w_mm, o->sensor_h_mm);
  if ((st = rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, NULL, &c.tr, err))) return st;
  if (isnan(o->film_distance_mm)) st = rtf_lens_focus(lens, RTF_LENS_REF_WAVELENGTH_NM, o->distances[0], &c.film, err);
  else c.film = o->film_distance_mm;
  rtf_choose_candidate *cand = NULL;
  rtf_model *best = NULL;
  size_t ncand = 0, chosen = SIZE_MAX;
  if (st) goto done;
  /* A sensor larger than the lens's image circle: judge the part of it the
   * lens lights (its corners get no light at all), and say so. */
  res->sensor_half_diagonal_mm = c.hd;
  double tstage = now_s();
  double circle;
  if ((st = image_circle(&c, c.hd, &circle, err))) goto done;
  if (!(circle > 0)) {
    st = rtf_error_set(err, RTF_EINVAL, "choose: no light reaches the film axis (film %g mm)", c.film);
    goto done;
  }
  if (circle < c.hd) {
    logf_(&c, "the %g x %g mm sensor (half-diagonal %.4g mm) is larger than the lens's image circle (radius "
          "%.4g mm at film %.6g mm): judged over the image circle", o->sensor_w_mm, o->sensor_h_mm, c.hd, circle,
          c.film);
    res->clipped = 1;
    c.hd = circle;
  }
  double hin;
  if ((st = input_height(&c, -o->plan.input_offset_mm, &hin, err))) goto done;
  if (!(hin > 0)) {
    st = rtf_error_set(err, RTF_EINVAL, "choose: no ray from the sensor (half-diagonal %g mm, film %g mm) "
                       "passes the lens", c.hd, c.film);
    goto done;
  }
  rtf_raydata_plan plan = o->plan;
  /* A little beyond the farthest ray, so the sensor's corner is inside the
   * fitted domain rather than on its edge. */
  plan.max_height_mm = 1.02 * hin;
  plan.progress = NULL;
  /* ... and at each height only the directions rays from the sensor take
   * (the disc of its half-diagonal, clipped to the image circle), with the
   * plan's margin: a lens may pass steeper rays that no film point here sends
   * and whose map is singular (total internal reflection bounds the Tessar's
   * pass region beyond 31 degrees; fitting them cost it three orders of
   * magnitude in position error over the rays that matter). */
  plan.film_distance_mm = c.film;
  plan.film_radius_mm = c.hd;
  rtf_recipe_plan(&o->base, &plan);
  double t0 = now_s();
  res->setup_seconds = t0 - tstage;
  if ((st = rtf_raydata_generate(c.tr, &plan, &c.rd, err))) {
    if (st != RTF_EINVAL) goto done;
    /* The sensor reaches past the lens's own field: sample the whole field. */
    plan.max_height_mm = 0;
    if ((st = rtf_raydata_generate(c.tr, &plan, &c.rd, err))) goto done;
  }
  /* The ray-pass functions follow the pupil boundary itself, bisected
   * through the lens at every height of the data set. */
  if ((st = rtf_boundary_trace(c.tr, c.rd, NULL, &c.bd, err))) goto done;
  res->half_diagonal_mm = c.hd;
  res->max_input_height_mm = c.rd->plan.max_height_mm;
  res->film_distance_mm = c.film;
  res->data_rays = c.rd->n;
  res->data_seconds = now_s() - t0;
  logf_(&c, "sensor half-diagonal %.4g mm reaches input-plane height %.4g mm; data set %zu rays over "
        "%zu heights and its boundary (%.1f s; image circle and field %.1f s); film distance %.6g mm", c.hd,
        c.rd->plan.max_height_mm, c.rd->n, c.rd->nheights, res->data_seconds, res->setup_seconds, c.film);
  t0 = now_s();
  if ((st = make_reference(&c, err))) goto done;
  res->reference_seconds = now_s() - t0;
  t0 = now_s();
  const rtf_raypass_method *const *rps = o->raypass;
  const size_t nrp = o->nraypass;
  /* Dense degrees, the budgets of each selector, and the budgets again for
   * each raise of the dictionary's degree (by 6, at most to 30). */
  size_t raises = o->max_dictionary_degree > o->base.dictionary_degree
                      ? (size_t)(o->max_dictionary_degree - o->base.dictionary_degree + 5) / 6 : 0;
  size_t cap = nrp * ((size_t)o->max_dense_degree + (1 + raises) * o->nselectors * nb + 1);
  if (!(cand = rtf_calloc(cap, sizeof *cand))) {
    st = rtf_error_set(err, RTF_ENOMEM, "choose: out of memory");
    goto done;
  }
  for (size_t q = 0; q < nrp; q++) {
    /* Dense degrees from cheap to dear; the first that passes bounds the
     * rest. On an output plane only odd terms are fitted (the symmetries), so
     * an even degree would repeat the odd one below it. A model of another
     * ray-pass function replaces the best so far only when it is cheaper. */
    int step = c.rd->output == RTF_RAYDATA_PLANE ? 2 : 1;
    for (int d = 1; d <= o->max_dense_degree; d += step) {
      rtf_recipe job;
      rtf_recipe_dense(&o->base, d, &job);
      job.raypass = rps[q];
      rtf_model *m = NULL;
      rtf_error e2;
      if ((st = try_one(&c, &job, &cand[ncand], &m, &e2))) {
        if (c.unjudged) {
          if (err) *err = e2;
          goto done;
        }
        /* Too few rays for this degree: the dense search ends here. */
        logf_(&c, "dense degree %d: %s", d, e2.msg);
        st = RTF_OK;
        break;
      }
      rtf_choose_candidate *k = &cand[ncand++];
      int cheaper = !best || k->ops_per_ray < cand[chosen].ops_per_ray;
      if (k->passes && cheaper) {
        rtf_model_free(best);
        best = m;
        chosen = ncand - 1;
        break;
      }
      rtf_model_free(m);
      if (k->passes || !cheaper) break;
    }
    if ((st = try_sparse(&c, &o->base, rps[q], budgets, nb, cand, &ncand, &chosen, &best, err))) goto done;
  }
  /* Nothing met it, and the position RMS of the sparse models stopped
   * falling over their dictionary: the lens's map needs terms of a higher
   * degree than the dictionary holds (a lens whose rays leave a surface near
   * grazing: its map bends faster toward the edge of the field than degree
   * 15 follows). Raise the dictionary's degree, by 6 at a time up to
   * max_dictionary_degree, and try the sparse budgets again; say so. A lens
   * still falling, or limited by its ESF, is left to the message. */
  rtf_recipe raised = o->base;
  while (!best && nb && raised.dictionary_degree < o->max_dictionary_degree &&
         sparse_plateau(o, cand, ncand, raised.dictionary_degree)) {
    int from = raised.dictionary_degree;
    raised.dictionary_degree = from + 6 < o->max_dictionary_degree ? from + 6 : o->max_dictionary_degree;
    logf_(&c, "the sparse models' position RMS stopped falling above %g px with a degree-%d dictionary: "
          "trying a degree-%d one", o->tolerance_px, from, raised.dictionary_degree);
    res->raised_degree = raised.dictionary_degree;
    for (size_t q = 0; q < nrp && !best; q++)
      if ((st = try_sparse(&c, &raised, rps[q], budgets, nb, cand, &ncand, &chosen, &best, err))) goto done;
  }
  res->candidates_seconds = now_s() - t0;
  if (!best) st = explain_none(o, cand, ncand, err);
done:
  res->esf_noise_px = c.noise_px;
  res->esf_seed_noise_px = c.floor_px;
  res->esf_rays_per_pixel = c.rays;
  if (c.heldout) {
    rtf_eval_heldout_stats hs;
    rtf_eval_heldout_info(c.heldout, &hs);
    res->heldout_bytes = hs.bytes;
    res->heldout_stored = hs.stored;
  }
  res->heldout_builds = c.heldout_builds;
  res->heldout_seconds = c.heldout_seconds;
  rtf_eval_heldout_free(c.heldout);
  res->cand = cand;
  res->ncand = ncand;
  res->chosen = best ? chosen : ncand;
  *model = best;
  for (size_t k = 0; k < c.nesf; k++) {
    rtf_free(c.pos[k]);
    rtf_free(c.wpos[k]);
  }
  rtf_free(c.buf);
  rtf_raydata_free(c.rd);
  rtf_boundary_free(c.bd);
  json_decref(c.auto_json);
  rtf_tracer_free(c.tr);
  return st;
}
