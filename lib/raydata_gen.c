/* raydata_gen.c: the pupil sampler: a ray data set generated from the exact
 * tracer on the plan of raydata.h (paper section 4.2). Each field height gets
 * a polar grid on an ellipse that holds every passing ray found, so the
 * outermost ring lies beyond the pass region; the result obeys the invariants
 * of raydata.h by construction and is checked before it is returned. */
#include "raydata.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raydata_impl.h"

/*
 * The pupil of a field height is sampled in tangent space (dx/dz, dy/dz): the
 * aim point of a ray is input + (tx, ty, 1), i.e. a plane 1 mm in front of the
 * input point. Any plane parallel to the input plane gives the same grid up to
 * scale, and this one exists for every input offset, including 0 where the
 * input plane is the sensor-side vertex plane itself.
 *
 * Per height: find a passing seed (near where rays passed at the previous
 * height, else the axial or paraxial chief direction, else a coarse global
 * scan), then the boundary of the passing region along many directions from
 * the seed (march outward, then bisect), mirror it (the set is symmetric in
 * tx), and take the axis-aligned ellipse centred on x = 0 that holds every
 * boundary point, widened by the plan's margin. The polar grid lies on that
 * ellipse, so the outermost ring is beyond every passing ray found.
 */

#define GEN_BOUNDARY_ANGLES 128 /* directions in which the pass boundary is found */
#define GEN_LOCAL_GRID 21       /* samples per side of the search near the last region */
#define GEN_GLOBAL_GRID 81      /* samples per side of the coarse global scan */
#define GEN_GLOBAL_T 2.0        /* half-width of that scan in tangent (63 degrees) */
#define GEN_MAX_T 20.0          /* no ray steeper than this tangent (87 degrees) */

typedef struct gen_geom {
  const rtf_tracer *tr;
  double z0; /* input plane, lens coordinates */
  /* Rays from a film disc only (plan.film_radius_mm > 0): the film's
   * distance in front of the input plane, film_gap = film distance - input
   * offset, and the disc's radius squared; film_r2 = 0 means every ray. */
  double film_gap, film_r2;
} gen_geom;

/* Where passing rays were seen at some height: a passing tangent (cx, cy) and
 * half-sizes of a box around the passing samples. */
typedef struct gen_hint {
  int have;
  double cx, cy, hx, hy;
} gen_hint;

/* The sampling ellipse of one height in tangent space: centre (0, cy). */
typedef struct gen_pupil {
  double cy, a, b;
  int found; /* 0: nothing passes here; the ellipse is a neighbour's */
} gen_pupil;

static void tangent_ray(double y, double z0, double tx, double ty, rtf_ray *r) {
  double s = 1 / sqrt(tx * tx + ty * ty + 1);
  r->o[0] = 0;
  r->o[1] = y;
  r->o[2] = z0;
  r->d[0] = tx * s;
  r->d[1] = ty * s;
  r->d[2] = s;
}

static int gen_passes(const gen_geom *g, double y, double tx, double ty) {
  /* A ray from the film point (fx, fy) reaches the input point (0, y) with
   * tangent ((0 - fx), (y - fy)) / film_gap: the film point it comes from. */
  if (g->film_r2 > 0) {
    double fx = -g->film_gap * tx, fy = y - g->film_gap * ty;
    if (!(fx * fx + fy * fy <= g->film_r2)) return 0;
  }
  rtf_ray in, out;
  tangent_ray(y, g->z0, tx, ty, &in);
  return rtf_tracer_trace(g->tr, &in, &out, NULL) == RTF_RAY_PASS;
}

/* Scan an m x m grid over [cx -+ hx] x [cy -+ hy]. On finding passing samples,
 * *h gets a seed near their centroid and a box one cell wider than theirs. */
static int gen_scan(const gen_geom *g, double y, double cx, double cy, double hx, double hy,
                    int m, gen_hint *h) {
  /* Pass flags in parallel, sums in a fixed order: the seed, and so the whole
   * data set, must not depend on the number of threads. */
  uint8_t ok[GEN_GLOBAL_GRID * GEN_GLOBAL_GRID];
  double cell_x = 2 * hx / (m - 1), cell_y = 2 * hy / (m - 1);
#ifdef _OPENMP
#pragma omp parallel for schedule(static) if (m > GEN_LOCAL_GRID)
#endif
  for (int i = 0; i < m * m; i++)
    ok[i] = (uint8_t)gen_passes(g, y, cx - hx + cell_x * (i % m), cy - hy + cell_y * (i / m));
  double sx = 0, sy = 0, x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
  long k = 0;
  for (int i = 0; i < m * m; i++) {
    if (!ok[i]) continue;
    double tx = cx - hx + cell_x * (i % m), ty = cy - hy + cell_y * (i / m);
    sx += tx;
    sy += ty;
    k++;
    x0 = fmin(x0, tx);
    x1 = fmax(x1, tx);
    y0 = fmin(y0, ty);
    y1 = fmax(y1, ty);
  }
  if (k == 0) return 0;
  double mx = sx / k, my = sy / k;
  if (!gen_passes(g, y, mx, my)) {
    /* Centroid outside a non-convex region: the passing sample nearest it. */
    double best = INFINITY;
    for (int i = 0; i < m * m; i++) {
      double tx = cx - hx + cell_x * (i % m), ty = cy - hy + cell_y * (i / m);
      double d2 = (tx - mx) * (tx - mx) + (ty - my) * (ty - my);
      if (ok[i] && d2 < best) {
        best = d2;
        h->cx = tx;
        h->cy = ty;
      }
    }
  } else {
    h->cx = mx;
    h->cy = my;
  }
  h->have = 1;
  h->hx = fmax(fmax(x1 - h->cx, h->cx - x0) + cell_x, 1e-9);
  h->hy = fmax(fmax(y1 - h->cy, h->cy - y0) + cell_y, 1e-9);
  return 1;
}

/* Find passing rays at height y: near `prev`, then at the extra seeds
 * (tangent pairs), then by the global scan. */
static int gen_find(const gen_geom *g, double y, const gen_hint *prev, const double *seeds,
                    int nseeds, gen_hint *out) {
  if (prev && prev->have &&
      gen_scan(g, y, prev->cx, prev->cy, 1.5 * prev->hx, 1.5 * prev->hy, GEN_LOCAL_GRID, out))
    return 1;
  for (int s = 0; s < nseeds; s++) {
    double tx = seeds[2 * s], ty = seeds[2 * s + 1];
    if (isfinite(tx) && isfinite(ty) && gen_passes(g, y, tx, ty)) {
      double w = prev && prev->have ? fmax(prev->hx, prev->hy) : 0.01;
      *out = (gen_hint){1, tx, ty, w, w};
      return 1;
    }
  }
  return gen_scan(g, y, 0, 0, GEN_GLOBAL_T, GEN_GLOBAL_T, GEN_GLOBAL_GRID, out);
}

/* Boundary of the passing region from the seed (sx0, sy0) along
 * GEN_BOUNDARY_ANGLES directions (ex cos phi, ey sin phi): march outward
 * geometrically to the first failing sample, then bisect between it and the
 * last passing one; the failing end is stored, so every passing point on the
 * line lies before it. */
static void gen_boundary(const gen_geom *g, double y, double sx0, double sy0, double ex,
                         double ey, int nang, double *bx, double *by) {
  /* Steps in units of (ex, ey), the extent expected: the boundary lies near
   * r = 1, a first step of 0.05 reaches it in about 14 steps and a region
   * smaller than expected is still found by the bisection from the start. */
  double smax = fmax(ex, ey), r0 = 0.05, rmax = GEN_MAX_T / smax;
  for (int j = 0; j < nang; j++) {
    double phi = 2 * M_PI * j / nang;
    double ux = ex * cos(phi), uy = ey * sin(phi);
    double lo = 0, hi = r0;
    while (hi < rmax && gen_passes(g, y, sx0 + hi * ux, sy0 + hi * uy)) {
      lo = hi;
      hi *= 1.25;
    }
    if (hi >= rmax) hi = lo = rmax;
    /* 1e-6 relative: far below the margin, which is what covers the rest. */
    while (hi - lo > 1e-6 * hi) {
      double mid = 0.5 * (lo + hi);
      if (gen_passes(g, y, sx0 + mid * ux, sy0 + mid * uy)) lo = mid; else hi = mid;
    }
    bx[j] = sx0 + hi * ux;
    by[j] = sy0 + hi * uy;
  }
}

/* The pupil ellipse of a height from a passing seed. The boundary is searched
 * along directions spread evenly in coordinates scaled by the extents found
 * so far, and again until the extents settle: a region that is a thin sliver
 * (near the largest height, two apertures barely overlap) is then sampled as
 * densely at its tips as a round one. */
static void gen_pupil_of(const gen_geom *g, double y, const gen_hint *h, double margin,
                         gen_pupil *p) {
  double bx[GEN_BOUNDARY_ANGLES], by[GEN_BOUNDARY_ANGLES];
  double ex = fmax(fmax(h->hx, h->hy), 1e-6), ey = ex, sx0 = h->cx, sy0 = h->cy;
  double hx = 0, hy = 0, cy = sy0;
  int nang = GEN_BOUNDARY_ANGLES / 4; /* the first pass only finds the scale */
  for (int it = 0; it < 6; it++) {
    gen_boundary(g, y, sx0, sy0, ex, ey, nang, bx, by);
    /* Mirror symmetry about the y-z plane: the region is symmetric in tx. */
    double nhx = 0, y0 = INFINITY, y1 = -INFINITY;
    for (int j = 0; j < nang; j++) {
      nhx = fmax(nhx, fabs(bx[j]));
      y0 = fmin(y0, by[j]);
      y1 = fmax(y1, by[j]);
    }
    double nhy = 0.5 * (y1 - y0), floor_h = 1e-12 + 1e-9 * fmax(nhx, nhy);
    nhx = fmax(nhx, floor_h);
    nhy = fmax(nhy, floor_h);
    cy = 0.5 * (y0 + y1);
    /* Settled to 1%: the directions are then as even as they will get. */
    int settled = nang == GEN_BOUNDARY_ANGLES && fabs(nhx - hx) <= 1e-2 * nhx &&
                  fabs(nhy - hy) <= 1e-2 * nhy;
    hx = nhx;
    hy = nhy;
    if (settled) break;
    nang = GEN_BOUNDARY_ANGLES;
    ex = hx;
    ey = hy;
    /* Search from the middle of the region when it passes there. */
    if (gen_passes(g, y, 0, cy)) {
      sx0 = 0;
      sy0 = cy;
    }
  }
  /* Scale the box-shaped ellipse until it holds every boundary point. */
  double s = 1;
  for (int j = 0; j < nang; j++) {
    double u = bx[j] / hx, v = (by[j] - cy) / hy;
    s = fmax(s, sqrt(u * u + v * v));
  }
  p->cy = cy;
  p->a = hx * s * (1 + margin);
  p->b = hy * s * (1 + margin);
  p->found = 1;
}

/* Field height k of nh evenly from 0 to ymax; the last is ymax itself, not a
 * rounding of ymax (nh - 1) / (nh - 1), which may lie above it (where nothing
 * passes, when ymax is the largest passing height). */
static double field_height(size_t k, size_t nh, double ymax) {
  if (nh < 2 || k == 0) return 0;
  return k == nh - 1 ? ymax : ymax * (double)k / (double)(nh - 1);
}

/* Paraxial chief direction at height y: toward the centre of the exit pupil;
 * with rays from a film disc only, from the film's centre instead (the middle
 * of the cone those rays fill, which a narrow disc may leave far from the
 * exit pupil's direction). */
static double chief_tangent(const gen_geom *g, double y, double exit_pupil_z) {
  if (g->film_r2 > 0) return y / g->film_gap;
  double L = exit_pupil_z - g->z0;
  return fabs(L) > 1e-9 ? -y / L : NAN;
}

/* The largest height at which anything passes: bisection on "rays are found",
 * each trial searching near the last height that passed. */
static int gen_max_height(const gen_geom *g, double ep_z, const gen_hint *h0, double *ymax,
                          gen_hint *hint_at_max, rtf_error *err) {
  const rtf_lens *L = rtf_tracer_lens(g->tr);
  double amax = 0;
  for (size_t i = 0; i < L->nsurf; i++) amax = fmax(amax, L->surf[i].semi_aperture);
  gen_hint lo_hint = *h0, tmp;
  double lo = 0, hi = amax + GEN_MAX_T * fabs(g->z0) + 1;
  for (int k = 0;; k++) {
    double seeds[2] = {0, chief_tangent(g, hi, ep_z)};
    if (!gen_find(g, hi, &lo_hint, seeds, 1, &tmp)) break;
    if (k == 8)
      return rtf_error_set(err, RTF_ENOCONV,
                           "ray data: rays still pass at field height %g mm; give --max-height",
                           hi);
    lo = hi;
    lo_hint = tmp;
    hi *= 2;
  }
  while (hi - lo > 1e-9 * hi) {
    double mid = 0.5 * (lo + hi);
    double seeds[2] = {0, chief_tangent(g, mid, ep_z)};
    if (gen_find(g, mid, &lo_hint, seeds, 1, &tmp)) {
      lo = mid;
      lo_hint = tmp;
    } else {
      hi = mid;
    }
  }
  *ymax = lo;
  *hint_at_max = lo_hint;
  return RTF_OK;
}

static int plan_problem(const rtf_raydata_plan *p, rtf_error *err) {
  if (p->heights < 1 || p->heights > UINT32_MAX)
    return rtf_error_set(err, RTF_EINVAL, "plan: %zu field heights (need 1 to 2^32-1)",
                         p->heights);
  if (p->rings > 0 && p->angle_factor < 1)
    return rtf_error_set(err, RTF_EINVAL, "plan: angle factor must be >= 1 with %zu rings",
                         p->rings);
  if (!(isfinite(p->max_height_mm) && p->max_height_mm >= 0))
    return rtf_error_set(err, RTF_EINVAL, "plan: max height %g mm must be >= 0 (0 = find it)",
                         p->max_height_mm);
  if (!(isfinite(p->margin) && p->margin >= 0 && p->margin <= 10))
    return rtf_error_set(err, RTF_EINVAL, "plan: margin %g must lie in [0, 10]", p->margin);
  if (!(isfinite(p->input_offset_mm) && p->input_offset_mm >= 0))
    return rtf_error_set(err, RTF_EINVAL, "plan: input offset %g mm must be >= 0",
                         p->input_offset_mm);
  if (!(isfinite(p->film_radius_mm) && p->film_radius_mm >= 0))
    return rtf_error_set(err, RTF_EINVAL, "plan: film radius %g mm must be >= 0 (0 = every ray)",
                         p->film_radius_mm);
  if (p->film_radius_mm > 0 &&
      !(isfinite(p->film_distance_mm) && p->film_distance_mm > p->input_offset_mm))
    return rtf_error_set(err, RTF_EINVAL, "plan: film distance %g mm must lie beyond the input "
                         "plane (offset %g mm) when a film radius is given", p->film_distance_mm,
                         p->input_offset_mm);
  if (!isfinite(p->output_offset_mm))
    return rtf_error_set(err, RTF_EINVAL, "plan: output offset %g mm must be finite",
                         p->output_offset_mm);
  if (p->output != RTF_RAYDATA_PLANE && p->output != RTF_RAYDATA_SPHERE &&
      p->output != RTF_RAYDATA_FRONT)
    return rtf_error_set(err, RTF_EINVAL, "plan: unknown output surface kind %d", (int)p->output);
  if (p->output == RTF_RAYDATA_SPHERE &&
      !(isfinite(p->sphere_radius_mm) && p->sphere_radius_mm > 0 && isfinite(p->sphere_centre_mm)))
    return rtf_error_set(err, RTF_EINVAL, "plan: output sphere radius %g mm, centre %g mm: need "
                         "a finite radius > 0 and a finite centre", p->sphere_radius_mm,
                         p->sphere_centre_mm);
  return RTF_OK;
}

int rtf_raydata_generate(const rtf_tracer *tr0, const rtf_raydata_plan *plan, rtf_raydata **out,
                         rtf_error *err) {
  *out = NULL;
  if (!tr0 || !plan) return rtf_error_set(err, RTF_EINVAL, "ray data: no tracer or plan");
  int st = plan_problem(plan, err);
  if (st) return st;
  size_t per = rtf_raydata_plan_rays_per_height(plan);
  if (per == 0 || plan->heights > SIZE_MAX / per / sizeof(double))
    return rtf_error_set(err, RTF_EINVAL, "plan: %zu heights x %zu rings is too many rays",
                         plan->heights, plan->rings);
  const rtf_lens *L = rtf_tracer_lens(tr0);
  double wl = rtf_tracer_wavelength(tr0);
  /* A tracer of our own ending on the plan's output surface, so that the
   * metadata written describes exactly what was traced. */
  rtf_output o = {RTF_OUTPUT_PLANE, L->thickness + plan->output_offset_mm, 0};
  if (plan->output == RTF_RAYDATA_SPHERE)
    o = (rtf_output){RTF_OUTPUT_SPHERE, L->thickness + plan->sphere_centre_mm,
                     plan->sphere_radius_mm};
  else if (plan->output == RTF_RAYDATA_FRONT)
    o = (rtf_output){RTF_OUTPUT_FRONT, L->thickness, 0};
  rtf_tracer *tr;
  if ((st = rtf_tracer_new(L, wl, &o, &tr, err))) return st;
  gen_geom g = {tr, 0.0 - plan->input_offset_mm, 0, 0}; /* +0, not -0, at offset 0 */
  if (plan->film_radius_mm > 0) {
    g.film_gap = plan->film_distance_mm - plan->input_offset_mm;
    g.film_r2 = plan->film_radius_mm * plan->film_radius_mm;
  }
  size_t nh = plan->heights, n = nh * per, steps = 2 * nh, done = 0;
  rtf_raydata *rd = NULL;
  gen_pupil *pupil = rtf_malloc_array(nh, sizeof *pupil);
  gen_hint *seed = rtf_malloc_array(nh, sizeof *seed);
  uint8_t *status = rtf_malloc(n);
  if (!pupil || !seed || !status) {
    st = rtf_error_set(err, RTF_ENOMEM, "ray data: out of memory for %zu rays", n);
    goto done;
  }
  rtf_paraxial px;
  double ep_z = rtf_lens_paraxial(L, wl, &px, NULL) == RTF_OK ? px.exit_pupil_z_mm : NAN;

  /* Height 0: the axial ray, else the scan. */
  gen_hint h0 = {0, 0, 0, 0, 0};
  double axial[2] = {0, 0};
  if (!gen_find(&g, 0, NULL, axial, 1, &h0)) {
    st = rtf_error_set(err, RTF_EINVAL, "ray data: %s: no ray from the axis passes the lens",
                       L->name ? L->name : "lens");
    goto done;
  }
  double ymax = plan->max_height_mm;
  gen_hint hint_max = h0;
  if (ymax == 0 && nh > 1 && (st = gen_max_height(&g, ep_z, &h0, &ymax, &hint_max, err)))
    goto done;

  /* Seeds, height by height: each search starts where the last one found
   * rays (sequential and cheap: a small grid per height). */
  gen_hint prev = h0;
  for (size_t k = 0; k < nh; k++) {
    double y = field_height(k, nh, ymax);
    double seeds[4] = {hint_max.cx, hint_max.cy, 0, chief_tangent(&g, y, ep_z)};
    /* The bisection's last passing seed first at the largest height. */
    int last = k == nh - 1 && plan->max_height_mm == 0;
    seed[k].have = gen_find(&g, y, &prev, last ? seeds : seeds + 2, last ? 2 : 1, &seed[k]);
    if (seed[k].have) prev = seed[k];
  }
  /* Pupils from the seeds, heights in parallel: the costly part. */
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic, 1)
#endif
  for (size_t k = 0; k < nh; k++) {
    if (seed[k].have) gen_pupil_of(&g, field_height(k, nh, ymax), &seed[k], plan->margin, &pupil[k]);
#ifdef _OPENMP
#pragma omp critical(rtf_raydata_progress)
#endif
    {
      done++;
      if (plan->progress) plan->progress(plan->progress_user, done, steps);
    }
  }
  /* Where nothing passes, the neighbour's pupil: its rays are recorded as
   * failing, which is what the data should say. */
  for (size_t k = 0; k < nh; k++) {
    if (seed[k].have) continue;
    pupil[k] = k > 0 ? pupil[k - 1] : (gen_pupil){0, 0.01, 0.01, 0};
    pupil[k].found = 0;
  }

  if ((st = rtf_raydata_new(n, &rd, err))) goto done;
  rd->n = rd->in.n = rd->out.n = n;
  rd->nheights = nh;
  rd->failed_have_input = 1;
  if (L->name && rd_name_ok(L->name) && (st = rtf_raydata_set_name(rd, L->name, err))) goto done;
  rd->thickness_mm = L->thickness;
  rd->planeoffsetinput_mm = plan->input_offset_mm;
  rd->planeoffsetoutput_mm = plan->output_offset_mm;
  rd->output = plan->output;
  rd->sphere_radius_mm = plan->output == RTF_RAYDATA_SPHERE ? plan->sphere_radius_mm : NAN;
  rd->sphere_centre_mm = plan->output == RTF_RAYDATA_SPHERE ? plan->sphere_centre_mm : NAN;
  rd->wavelength_nm = wl;
  rd->plan = *plan;
  rd->plan.max_height_mm = ymax;
  rd->plan.progress = NULL;
  rd->plan.progress_user = NULL;

  /* Trace: heights in parallel, each into its own slice, so the order of the
   * output never depends on the threads. */
  const double thick = L->thickness;
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic, 1)
#endif
  for (size_t k = 0; k < nh; k++) {
    size_t b = k * per;
    double y = field_height(k, nh, ymax);
    const gen_pupil *p = &pupil[k];
    size_t i = b;
    for (size_t ring = 0; ring <= plan->rings; ring++) {
      size_t m = ring ? plan->angle_factor * ring : 1;
      double rho = plan->rings ? (double)ring / (double)plan->rings : 0;
      for (size_t j = 0; j < m; j++, i++) {
        double th = 2 * M_PI * (double)j / (double)m;
        rtf_ray r;
        tangent_ray(y, g.z0, p->a * rho * cos(th), p->cy + p->b * rho * sin(th), &r);
        rd->in.ox[i] = r.o[0];
        rd->in.oy[i] = r.o[1];
        rd->in.oz[i] = r.o[2];
        rd->in.dx[i] = r.d[0];
        rd->in.dy[i] = r.d[1];
        rd->in.dz[i] = r.d[2];
        rd->height[i] = (uint32_t)k;
      }
    }
    rtf_raybatch bin = {per, rd->in.ox + b, rd->in.oy + b, rd->in.oz + b,
                        rd->in.dx + b, rd->in.dy + b, rd->in.dz + b};
    rtf_raybatch bout = {per, rd->out.ox + b, rd->out.oy + b, rd->out.oz + b,
                         rd->out.dx + b, rd->out.dy + b, rd->out.dz + b};
    rtf_tracer_trace_batch(tr, &bin, &bout, status + b, NULL);
    for (size_t q = b; q < b + per; q++) {
      int pass = status[q] == RTF_RAY_PASS;
      rd->pass[q] = (uint8_t)pass;
      if (pass) {
        rd->out.oz[q] -= thick; /* output frame: from the scene-side vertex */
      } else {
        rd->out.ox[q] = rd->out.oy[q] = rd->out.oz[q] = NAN;
        rd->out.dx[q] = rd->out.dy[q] = rd->out.dz[q] = NAN;
      }
    }
#ifdef _OPENMP
#pragma omp critical(rtf_raydata_progress)
#endif
    {
      done++;
      if (plan->progress) plan->progress(plan->progress_user, done, steps);
    }
  }
  /* Heights must differ in y for the grouping invariant: a max height so small
   * that neighbouring heights round to the same y is refused. */
  if ((st = rtf_raydata_check(rd, err))) goto done;
  *out = rd;
  rd = NULL;
done:
  rtf_raydata_free(rd);
  rtf_free(pupil);
  rtf_free(seed);
  rtf_free(status);
  rtf_tracer_free(tr);
  return st;
}
