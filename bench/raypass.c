/* bench/raypass.c: measures the ray-pass methods on the exact lenses
 * (not a test): training samples from the exact tracer on a polar grid at
 * sampled heights, then per lens and method the misclassification on held-out
 * heights (midway between the training ones), relative illumination from the
 * ray-pass function alone against the exact lens and against Zemax, size and
 * query cost. With --model: whole models instead (a dense degree-11 fit of
 * a traced data set of 25 heights x 16 rings with its boundary, once per
 * ray-pass function), timed side by side in this process through
 * rtf_model_apply_batch over the data set's rays, as a ratio to the model
 * with minimal ellipses. Usage: bench/raypass [--model] [LENS ...] (default:
 * the six paper lenses); RTF_LENS_PATH and RTF_REFERENCE as for the tests.
 * Prints a Markdown table. */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "clock.h"
#include "build.h"
#include "relillum.h"

typedef struct set {
  size_t n;
  double *r, *px, *py, *heights;
  uint8_t *pass;
  size_t *hi;
  size_t nh;
} set;

/* Training rays as a data-set generator would make them: from (0, r,
 * input_z) toward a polar grid (rings, 18 k angles on ring k) on the
 * ray-pass plane, over a disc around where the lens lets light through at
 * that height (found by a coarse trace toward the sensor-side vertex disc),
 * widened by 60 % so that failing rays surround the passing ones. */
static void make_set(const rtf_tracer *tr, double input_z, double dist, size_t nh,
                     const double *heights, size_t rings, double disc, set *s) {
  size_t per = 1;
  for (size_t k = 1; k <= rings; k++) per += 18 * k;
  s->n = per * nh;
  s->nh = nh;
  s->r = malloc(s->n * sizeof(double));
  s->px = malloc(s->n * sizeof(double));
  s->py = malloc(s->n * sizeof(double));
  s->pass = malloc(s->n);
  s->hi = malloc(s->n * sizeof(size_t));
  s->heights = malloc(nh * sizeof(double));
  size_t i = 0;
  for (size_t h = 0; h < nh; h++) {
    double r = heights[h];
    s->heights[h] = r;
    /* coarse search: 160 x 160 rays toward the vertex disc */
    double x1 = 0, y0 = INFINITY, y1 = -INFINITY;
    for (int a = 0; a < 160; a++)
      for (int b = 0; b < 160; b++) {
        double x = disc * (2 * (a + 0.5) / 160 - 1), y = disc * (2 * (b + 0.5) / 160 - 1);
        if (x * x + y * y > disc * disc) continue;
        double v[3] = {x, y - r, -input_z}, len = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        rtf_ray in = {{0, r, input_z}, {v[0] / len, v[1] / len, v[2] / len}}, out;
        if (rtf_tracer_trace(tr, &in, &out, NULL) != RTF_RAY_PASS) continue;
        double rr, px, py;
        rtf_raypass_project(dist, &in, &rr, &px, &py);
        x1 = fmax(x1, fabs(px)), y0 = fmin(y0, py), y1 = fmax(y1, py);
      }
    double cy, rad;
    if (y1 >= y0) {
      cy = 0.5 * (y0 + y1);
      rad = 1.6 * fmax(x1, 0.5 * (y1 - y0)) + 0.02 * disc;
    } else {
      cy = r, rad = disc; /* nothing passes: sample broadly anyway */
    }
    for (size_t k = 0; k <= rings; k++) {
      size_t na = k ? 18 * k : 1;
      for (size_t a = 0; a < na; a++) {
        double rho = rad * (double)k / (double)rings, phi = 2 * M_PI * (double)a / (double)na;
        double v[3] = {rho * cos(phi), cy + rho * sin(phi) - r, dist};
        double len = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        rtf_ray in = {{0, r, input_z}, {v[0] / len, v[1] / len, v[2] / len}}, out;
        double rr;
        rtf_raypass_project(dist, &in, &rr, &s->px[i], &s->py[i]);
        s->r[i] = r;
        s->pass[i] = rtf_tracer_trace(tr, &in, &out, NULL) == RTF_RAY_PASS;
        s->hi[i] = h;
        i++;
      }
    }
  }
}

static void free_set(set *s) {
  free(s->r), free(s->px), free(s->py), free(s->pass), free(s->hi), free(s->heights);
}

static size_t read_curve(const char *path, double *x, double *y, size_t max) {
  FILE *f = fopen(path, "r");
  if (!f) return 0;
  size_t n = 0;
  while (n < max && fscanf(f, "%lf,%lf", &x[n], &y[n]) == 2) n++;
  fclose(f);
  return n;
}

static const char *zemax_csv(const char *lens) {
  if (strcmp(lens, "wideangle200deg") == 0) return "wideangle200deg-circle-relativeillum-zemax.csv";
  static char buf[128];
  snprintf(buf, sizeof buf, "%s-relativeillum-zemax.csv", lens);
  return buf;
}

static int bench_lens(const char *name) {
  rtf_lens *lens;
  rtf_tracer *tr;
  rtf_error e;
  if (rtf_lens_load(name, &lens, &e)) return fprintf(stderr, "%s\n", e.msg), 1;
  rtf_output front = {.kind = RTF_OUTPUT_FRONT};
  if (rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, &front, &tr, &e))
    return fprintf(stderr, "%s\n", e.msg), 1;
  double a_last = lens->surf[lens->nsurf - 1].semi_aperture;
  /* Small lenses get small offsets: the paper's 5 mm and 17 mm are for
   * lenses with apertures of several mm. */
  double film;
  if (strcmp(name, "dgauss28deg") == 0) film = 57.315;
  else if (rtf_lens_focus(lens, RTF_LENS_REF_WAVELENGTH_NM, INFINITY, &film, &e))
    return fprintf(stderr, "%s\n", e.msg), 1;
  /* the paper's planes (input 5 mm before the lens, ray-pass plane 17 mm
   * further) for lenses with room behind them; the tiny wide-angle and
   * inverse telephoto lenses get planes scaled to their back focus */
  double off = film > 10 ? 5.0 : film / 4, dist = film > 10 ? 17.0 : film / 2;
  char path[512];
  const char *ref = getenv("RTF_REFERENCE");
  snprintf(path, sizeof path, "%s/zemax-relative-illumination/%s", ref ? ref : "tests/reference",
           zemax_csv(name));
  double zx[64], zy[64];
  size_t nz = read_curve(path, zx, zy, 64);
  if (nz == 0) return fprintf(stderr, "%s: cannot read\n", path), 1;
  /* input heights that rays from the film field can reach on their way to
   * the sensor-side element: from film height h toward the rim at +-a the
   * ray crosses the input plane at most at a (1 - off/film) + h off/film;
   * 1.15 a for rays past a curved last surface, and 10 % more */
  double rmax = 1.1 * (1.15 * a_last + zx[nz - 1] * off / film);
  /* ... but no further than light passes at all (a coarse scan): heights
   * past the edge of the field would only be empty ones */
  {
    double last = 0, disc = 1.15 * a_last;
    for (int j = 0; j <= 100; j++) {
      double r = rmax * j / 100, any = 0;
      for (int a = 0; a < 160 && !any; a++)
        for (int b = 0; b < 160 && !any; b++) {
          double x = disc * (2 * (a + 0.5) / 160 - 1), y = disc * (2 * (b + 0.5) / 160 - 1);
          double v[3] = {x, y - r, off}, len = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
          rtf_ray in = {{0, r, -off}, {v[0] / len, v[1] / len, v[2] / len}}, out;
          any = rtf_tracer_trace(tr, &in, &out, NULL) == RTF_RAY_PASS;
        }
      if (any) last = r;
    }
    if (last > 0 && last * 1.1 < rmax) rmax = last * 1.1;
  }
  enum { NH = 21 };
  double ht[NH], hv[NH - 1];
  for (int k = 0; k < NH; k++) ht[k] = rmax * k / (NH - 1);
  for (int k = 0; k < NH - 1; k++) hv[k] = rmax * (k + 0.5) / (NH - 1);
  set train, test;
  make_set(tr, -off, dist, NH, ht, 30, 1.15 * a_last, &train);
  make_set(tr, -off, dist, NH - 1, hv, 30, 1.15 * a_last, &test);
  size_t tp = 0;
  for (size_t i = 0; i < test.n; i++) tp += test.pass[i];

  /* exact-lens relative illumination */
  rtf_mapper m;
  rtf_tracer_mapper(tr, &m);
  rtf_relillum_options ro;
  rtf_relillum_options_default(&ro);
  ro.grid = 192;
  double ex[64], ri[64];
  if (rtf_relillum_mapper(&m, film, nz, zx, &ro, ex, &e)) return fprintf(stderr, "%s\n", e.msg), 1;
  printf("| %s | exact | - | - | %.4f | - | - | (film %.3f mm, input offset %.3g, plane %.3g, heights to %.3g mm, %zu/%zu held-out pass) |\n",
         name, rtf_relillum_rmse(nz, zx, ex, nz, zx, zy), film, off, dist, rmax, tp, test.n);

  rtf_raypass_samples s = {.n = train.n, .r = train.r, .px = train.px, .py = train.py,
                           .pass = train.pass, .height_index = train.hi, .nheights = NH,
                           .heights = train.heights, .plane_distance = dist};
  const rtf_raypass_method *meth[4] = {&rtf_raypass_ellipse, &rtf_raypass_circles, &rtf_raypass_nnmask,
                                       &rtf_raypass_radial};
  uint8_t *out = malloc(test.n);
  for (int k = 0; k < 4; k++) {
    rtf_raypass *rp;
    double t0 = bench_now();
    if (rtf_raypass_fit(meth[k], &s, NULL, &rp, &e)) {
      printf("| %s | %s | fit failed: %s |\n", name, rtf_raypass_method_label(meth[k]), e.msg);
      continue;
    }
    double tfit = bench_now() - t0;
    size_t wrong = 0, fp = 0, fn = 0, refused = 0;
    int reps = 0;
    t0 = bench_now();
    do {
      rtf_raypass_classify_batch(rp, test.n, test.r, test.px, test.py, out);
      reps++;
    } while (bench_now() - t0 < 0.2);
    double ns = (bench_now() - t0) / (reps * (double)test.n) * 1e9;
    size_t perh[NH] = {0}, refh[NH] = {0}, refpass = 0;
    for (size_t i = 0; i < test.n; i++) {
      int p = out[i] == RTF_RAYPASS_PASS;
      refused += out[i] == RTF_RAYPASS_REFUSED;
      if (out[i] == RTF_RAYPASS_REFUSED) refh[test.hi[i]]++, refpass += test.pass[i];
      if (p != test.pass[i]) wrong++, fp += p, fn += !p, perh[test.hi[i]]++;
    }
    if (getenv("RP_BENCH_VERBOSE")) {
      fprintf(stderr, "%s %s wrong per held-out height:", name, rtf_raypass_method_name(rp));
      for (int k = 0; k < NH - 1; k++) fprintf(stderr, " %zu", perh[k]);
      fprintf(stderr, "\n  refused per height (%zu of them passing):", refpass);
      for (int k = 0; k < NH - 1; k++) fprintf(stderr, " %zu", refh[k]);
      fprintf(stderr, "\n");
    }
    rtf_relillum_geometry g = {.film_distance = film, .input_z = -off, .max_input_height = rmax};
    int st = rtf_relillum_raypass(rp, &g, nz, zx, &ro, ri, &e);
    double vs_exact = st ? NAN : rtf_relillum_rmse(nz, zx, ri, nz, zx, ex);
    if (getenv("RP_BENCH_VERBOSE") && !st) {
      fprintf(stderr, "  RI (h exact model zemax):");
      for (size_t j = 0; j < nz; j += 2) fprintf(stderr, " [%.2f %.3f %.3f %.3f]", zx[j], ex[j], ri[j], zy[j]);
      fprintf(stderr, "\n");
    }
    double vs_zemax = st ? NAN : rtf_relillum_rmse(nz, zx, ri, nz, zx, zy);
    char extra[256] = "";
    if (k == 1) {
      int o = snprintf(extra, sizeof extra, "polish %s; R, s:", rtf_raypass_circles_polish(rp));
      for (size_t c = 0; c < rtf_raypass_circles_count(rp) && o < (int)sizeof extra - 24; c++) {
        double R, sv;
        rtf_raypass_circles_get(rp, c, &R, &sv);
        o += snprintf(extra + o, sizeof extra - (size_t)o, " (%.2f, %.3f)", R, sv);
      }
    }
    if (k == 0) snprintf(extra, sizeof extra, "%zu fallback heights", rtf_raypass_fallbacks(rp));
    printf("| %s | %s | %.4f (fp %zu, fn %zu, refused %zu) | %.4f | %.4f | %zu B | %.1f | fit %.2f s; %s |\n", name,
           rtf_raypass_method_name(rp), (double)wrong / test.n, fp, fn, refused, vs_exact, vs_zemax,
           rtf_raypass_size_bytes(rp), ns, tfit, extra);
    fflush(stdout);
    rtf_raypass_free(rp);
  }
  free(out);
  free_set(&train);
  free_set(&test);
  rtf_tracer_free(tr);
  rtf_lens_free(lens);
  return 0;
}

/* ---- whole models, side by side ---- */

enum { NMODEL = 4, CHUNK = 1024, ROUNDS = 15 };

static int bench_model(const char *name) {
  rtf_lens *lens;
  rtf_tracer *tr;
  rtf_error e;
  if (rtf_lens_load(name, &lens, &e)) return fprintf(stderr, "%s\n", e.msg), 1;
  rtf_output plane = {.kind = RTF_OUTPUT_PLANE};
  if (rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, &plane, &tr, &e)) return fprintf(stderr, "%s\n", e.msg), 1;
  rtf_raydata_plan plan;
  rtf_raydata_plan_default(&plan);
  plan.heights = 25, plan.rings = 16; /* experiments/raypass's plan */
  rtf_raydata *rd;
  rtf_boundary *bd;
  if (rtf_raydata_generate(tr, &plan, &rd, &e) || rtf_boundary_trace(tr, rd, NULL, &bd, &e))
    return fprintf(stderr, "%s: %s\n", name, e.msg), 1;
  const rtf_raypass_method *meth[NMODEL] = {&rtf_raypass_ellipse, &rtf_raypass_nnmask, &rtf_raypass_radial,
                                            &rtf_raypass_circles};
  rtf_model *m[NMODEL] = {NULL};
  for (int k = 0; k < NMODEL; k++) {
    rtf_build_options o;
    rtf_build_options_default(&o);
    o.method = RTF_BUILD_DENSE;
    o.degree = 11;
    o.raypass = meth[k];
    o.boundary = bd;
    o.check_fit = 0;
    const rtf_raydata *sets[1] = {rd};
    rtf_build_report rep;
    if (rtf_build_model(sets, 1, &o, &m[k], &rep, &e)) {
      printf("| %s | %s | fit failed: %s |\n", name, rtf_raypass_method_label(meth[k]), e.msg);
      m[k] = NULL;
    }
  }
  /* every ray of the data set, passing or not, in chunks; per chunk and
   * model the best of ROUNDS rounds, the models taking turns every round */
  const size_t n = rd->n, nch = (n + CHUNK - 1) / CHUNK;
  double *best = malloc(NMODEL * nch * sizeof *best);
  double *ws = malloc(rtf_model_workspace_size(CHUNK) * sizeof *ws);
  double *o6 = malloc(6 * CHUNK * sizeof *o6);
  uint8_t *st = malloc(CHUNK);
  size_t passed[NMODEL] = {0};
  for (size_t i = 0; i < NMODEL * nch; i++) best[i] = INFINITY;
  for (int round = 0; round < ROUNDS; round++)
    for (int k = 0; k < NMODEL; k++) {
      if (!m[k]) continue;
      for (size_t c = 0; c < nch; c++) {
        size_t a = c * CHUNK, len = n - a < CHUNK ? n - a : CHUNK;
        rtf_raybatch in = {len, rd->in.ox + a, rd->in.oy + a, rd->in.oz + a, rd->in.dx + a, rd->in.dy + a, rd->in.dz + a};
        rtf_raybatch out = {len, o6, o6 + CHUNK, o6 + 2 * CHUNK, o6 + 3 * CHUNK, o6 + 4 * CHUNK, o6 + 5 * CHUNK};
        double t0 = bench_now();
        rtf_model_apply_batch(m[k], 0, &in, &out, st, ws);
        double t = bench_now() - t0;
        if (t < best[k * nch + c]) best[k * nch + c] = t;
        if (round == 0)
          for (size_t i = 0; i < len; i++) passed[k] += st[i] == RTF_MODEL_PASS;
      }
    }
  double ns[NMODEL];
  for (int k = 0; k < NMODEL; k++) {
    double sum = 0;
    for (size_t c = 0; c < nch; c++) sum += best[k * nch + c];
    ns[k] = sum / (double)n * 1e9;
  }
  for (int k = 0; k < NMODEL; k++) {
    if (!m[k]) continue;
    const rtf_raypass *rp = m[k]->wl[0].raypass;
    json_t *j = NULL;
    size_t jb = 0;
    if (rtf_raypass_to_json(rp, &j, &e) == RTF_OK) {
      char *t = json_dumps(j, JSON_COMPACT | JSON_REAL_PRECISION(17));
      jb = t ? strlen(t) : 0;
      free(t);
      json_decref(j);
    }
    printf("| %s | %s | %.1f | %.2f | %zu B | %zu B | %zu of %zu |\n", name, rtf_raypass_method_name(rp), ns[k],
           m[0] ? ns[k] / ns[0] : NAN, rtf_raypass_size_bytes(rp), jb, passed[k], n);
    fflush(stdout);
  }
  for (int k = 0; k < NMODEL; k++) rtf_model_free(m[k]);
  free(best), free(ws), free(o6), free(st);
  rtf_boundary_free(bd);
  rtf_raydata_free(rd);
  rtf_tracer_free(tr);
  rtf_lens_free(lens);
  return 0;
}

int main(int argc, char **argv) {
  const char *def[] = {"dgauss28deg", "petzval", "wideangle200deg", "cooke40deg", "tessar", "inversetelephoto"};
  int model = argc > 1 && strcmp(argv[1], "--model") == 0, a0 = 1 + model;
  if (model) {
    printf("| lens | method | whole model ns/ray | / ellipses | size in memory | JSON (compact) | rays passing |\n");
    printf("|---|---|---|---|---|---|---|\n");
  } else {
    printf("| lens | method | misclassified (held-out heights) | RI RMSE vs exact | RI RMSE vs Zemax | size | ns/query | notes |\n");
    printf("|---|---|---|---|---|---|---|---|\n");
  }
  int rc = 0;
  if (argc > a0)
    for (int i = a0; i < argc; i++) rc |= model ? bench_model(argv[i]) : bench_lens(argv[i]);
  else
    for (size_t i = 0; i < sizeof def / sizeof def[0]; i++) rc |= model ? bench_model(def[i]) : bench_lens(def[i]);
  return rc;
}
