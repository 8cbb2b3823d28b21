/* raydata.c: the in-memory ray data set (raydata.h): the container, its
 * invariants and rtf_raydata_load, which picks the file format by its magic.
 * Every way in (append, the text reader in raydata_text.c, the binary reader in
 * raydata_bin.c) enforces the invariants listed in raydata.h, so code that
 * receives an rtf_raydata never re-checks them, and a set that passes
 * rtf_raydata_check writes and reads back bit for bit. The pupil sampler that
 * generates a set from the exact tracer is in raydata_gen.c. */
#include "raydata.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "fileio.h"
#include "raydata_impl.h"

void rd_columns(const rtf_raydata *rd, double *c[12]) {
  const rtf_raybatch *b[2] = {&rd->in, &rd->out};
  for (int k = 0; k < 2; k++) {
    c[6 * k + 0] = b[k]->ox;
    c[6 * k + 1] = b[k]->oy;
    c[6 * k + 2] = b[k]->oz;
    c[6 * k + 3] = b[k]->dx;
    c[6 * k + 4] = b[k]->dy;
    c[6 * k + 5] = b[k]->dz;
  }
}

static double **column_slot(rtf_raydata *rd, int j) {
  rtf_raybatch *b = j < 6 ? &rd->in : &rd->out;
  switch (j % 6) {
  case 0: return &b->ox;
  case 1: return &b->oy;
  case 2: return &b->oz;
  case 3: return &b->dx;
  case 4: return &b->dy;
  default: return &b->dz;
  }
}

void rtf_raydata_plan_default(rtf_raydata_plan *plan) {
  memset(plan, 0, sizeof *plan);
  plan->heights = 51;
  plan->rings = 30;
  plan->angle_factor = 18;
  plan->max_height_mm = 0;
  plan->margin = 0.05;
  plan->input_offset_mm = 0;
  plan->output = RTF_RAYDATA_PLANE;
  plan->output_offset_mm = 0;
  plan->sphere_radius_mm = NAN;
  plan->sphere_centre_mm = NAN;
}

size_t rtf_raydata_plan_rays_per_height(const rtf_raydata_plan *plan) {
  /* 1 + f * R (R + 1) / 2, with every step checked against overflow. */
  size_t r = plan->rings, f = plan->angle_factor;
  if (r == SIZE_MAX) return 0;
  size_t a = r, b = r + 1;
  if (a % 2 == 0) a /= 2; else b /= 2;
  if (a && b > SIZE_MAX / a) return 0;
  size_t t = a * b;
  if (f && t > SIZE_MAX / f) return 0;
  t *= f;
  if (t == SIZE_MAX) return 0;
  return t + 1;
}

int rtf_raydata_new(size_t cap, rtf_raydata **out, rtf_error *err) {
  *out = NULL;
  rtf_raydata *rd = rtf_calloc(1, sizeof *rd);
  if (!rd) return rtf_error_set(err, RTF_ENOMEM, "ray data set: out of memory");
  rd->failed_have_input = 1;
  rd->thickness_mm = NAN;
  rd->planeoffsetinput_mm = NAN;
  rd->planeoffsetoutput_mm = NAN;
  rd->output = RTF_RAYDATA_PLANE;
  rd->sphere_radius_mm = NAN;
  rd->sphere_centre_mm = NAN;
  rd->wavelength_nm = NAN;
  rd->plan.max_height_mm = NAN;
  rd->plan.margin = NAN;
  rd->plan.input_offset_mm = NAN;
  rd->plan.output_offset_mm = NAN;
  rd->plan.sphere_radius_mm = NAN;
  rd->plan.sphere_centre_mm = NAN;
  int st = rtf_raydata_reserve(rd, cap ? cap : 16, err);
  if (st != RTF_OK) {
    rtf_raydata_free(rd);
    return st;
  }
  *out = rd;
  return RTF_OK;
}

void rtf_raydata_free(rtf_raydata *rd) {
  if (!rd) return;
  for (int j = 0; j < 12; j++) rtf_free(*column_slot(rd, j));
  rtf_free(rd->pass);
  rtf_free(rd->height);
  rtf_free(rd->name);
  rtf_free(rd);
}

int rtf_raydata_reserve(rtf_raydata *rd, size_t cap, rtf_error *err) {
  if (cap <= rd->cap && rd->pass) return RTF_OK;
  if (cap > SIZE_MAX / sizeof(double))
    return rtf_error_set(err, RTF_ENOMEM, "ray data set: %zu rays do not fit in memory", cap);
  /* Each realloc either moves its column intact or leaves it alone, so a
   * failure part-way leaves every column valid and at least rd->cap long. */
  for (int j = 0; j < 12; j++) {
    double **slot = column_slot(rd, j);
    double *p = rtf_realloc(*slot, cap * sizeof(double));
    if (!p) return rtf_error_set(err, RTF_ENOMEM, "ray data set: out of memory for %zu rays", cap);
    *slot = p;
  }
  uint8_t *pass = rtf_realloc(rd->pass, cap);
  if (!pass) return rtf_error_set(err, RTF_ENOMEM, "ray data set: out of memory for %zu rays", cap);
  rd->pass = pass;
  uint32_t *h = rtf_realloc(rd->height, cap * sizeof *h);
  if (!h) return rtf_error_set(err, RTF_ENOMEM, "ray data set: out of memory for %zu rays", cap);
  rd->height = h;
  rd->cap = cap;
  return RTF_OK;
}

size_t rd_utf8_len(const unsigned char *p, size_t n) {
  unsigned char c = p[0];
  size_t len;
  unsigned cp;
  if (c < 0x80) return 1;
  if (c >= 0xc2 && c <= 0xdf) { len = 2; cp = c & 0x1f; }
  else if (c >= 0xe0 && c <= 0xef) { len = 3; cp = c & 0x0f; }
  else if (c >= 0xf0 && c <= 0xf4) { len = 4; cp = c & 0x07; }
  else return 0;
  if (len > n) return 0;
  for (size_t i = 1; i < len; i++) {
    if ((p[i] & 0xc0) != 0x80) return 0;
    cp = (cp << 6) | (p[i] & 0x3f);
  }
  if ((len == 3 && cp < 0x800) || (len == 4 && (cp < 0x10000 || cp > 0x10ffff)) ||
      (cp >= 0xd800 && cp <= 0xdfff))
    return 0; /* overlong, out of range or a surrogate */
  return len;
}

int rd_name_ok(const char *s) {
  size_t n = strlen(s);
  if (n == 0 || s[0] == ' ' || s[n - 1] == ' ') return 0;
  for (size_t i = 0; i < n;) {
    const unsigned char *p = (const unsigned char *)s + i;
    if (*p < 0x20 || *p == 0x7f) return 0;
    size_t k = rd_utf8_len(p, n - i);
    if (k == 0) return 0;
    i += k;
  }
  return 1;
}

int rtf_raydata_set_name(rtf_raydata *rd, const char *name, rtf_error *err) {
  if (name && !rd_name_ok(name))
    return rtf_error_set(err, RTF_EINVAL, "lens name is empty, has blanks at an end, a control character or invalid UTF-8");
  char *copy = NULL;
  if (name) {
    size_t n = strlen(name) + 1;
    copy = rtf_malloc(n);
    if (!copy) return rtf_error_set(err, RTF_ENOMEM, "lens name: out of memory");
    memcpy(copy, name, n);
  }
  rtf_free(rd->name);
  rd->name = copy;
  return RTF_OK;
}

/* The per-ray invariants of raydata.h for ray values v[12] (in, out) given
 * the previous ray (prev_h, prev_y; i == 0 means none). Returns NULL or a
 * static description of what is wrong. */
static const char *ray_problem(const double v[12], int pass, size_t h, int failed_have_input,
                               size_t i, size_t prev_h, double prev_y) {
  if (i == 0 ? h != 0 : (h != prev_h && h != prev_h + 1))
    return "height index must start at 0 and grow by 0 or 1 from ray to ray";
  if (i > 0 && h == prev_h && v[1] != prev_y)
    return "input y differs from the previous ray of the same height";
  if (i > 0 && h != prev_h && v[1] == prev_y)
    return "a new height must have a different input y from the previous one";
  if (pass) {
    for (int j = 0; j < 12; j++)
      if (!isfinite(v[j])) return "a passing ray needs twelve finite numbers";
    return NULL;
  }
  for (int j = 0; j < 3; j++)
    if (!isfinite(v[j])) return "a failed ray needs a finite input position";
  for (int j = 3; j < 6; j++) {
    if (failed_have_input && !isfinite(v[j]))
      return "a failed ray needs a finite input direction (failed_have_input is set)";
    if (!failed_have_input && !isnan(v[j]))
      return "a failed ray's input direction must be NaN (failed_have_input is not set)";
  }
  for (int j = 6; j < 12; j++)
    if (!isnan(v[j])) return "a failed ray's outputs must be NaN";
  return NULL;
}

int rtf_raydata_append(rtf_raydata *rd, const double in[6], const double *out, size_t height,
                       rtf_error *err) {
  double v[12];
  for (int j = 0; j < 6; j++) v[j] = in[j];
  for (int j = 0; j < 6; j++) v[6 + j] = out ? out[j] : NAN;
  size_t i = rd->n;
  const char *why = ray_problem(v, out != NULL, height, rd->failed_have_input, i,
                                i ? rd->height[i - 1] : 0, i ? rd->in.oy[i - 1] : 0);
  if (why) return rtf_error_set(err, RTF_EINVAL, "ray %zu: %s", i, why);
  if (height > UINT32_MAX)
    return rtf_error_set(err, RTF_EINVAL, "ray %zu: height index %zu too large", i, height);
  if (i == rd->cap) {
    size_t cap = rd->cap < 16 ? 16 : rd->cap + rd->cap / 2;
    int st = rtf_raydata_reserve(rd, cap, err);
    if (st != RTF_OK) return st;
  }
  double *c[12];
  rd_columns(rd, c);
  for (int j = 0; j < 12; j++) c[j][i] = v[j];
  rd->pass[i] = out != NULL;
  rd->height[i] = (uint32_t)height;
  rd->n = i + 1;
  rd->nheights = height + 1;
  rd->in.n = rd->out.n = rd->n;
  return RTF_OK;
}

/* Metadata: numbers unknown (NaN) or in their domain. */
static const char *meta_problem(const rtf_raydata *rd) {
  if (!isnan(rd->thickness_mm) && !(isfinite(rd->thickness_mm) && rd->thickness_mm >= 0))
    return "thickness_mm must be a finite number >= 0 (or NaN, unknown)";
  if (isinf(rd->planeoffsetinput_mm) || isinf(rd->planeoffsetoutput_mm))
    return "plane offsets must be finite (or NaN, unknown)";
  if (!isnan(rd->wavelength_nm) && !(isfinite(rd->wavelength_nm) && rd->wavelength_nm > 0))
    return "wavelength_nm must be a finite number > 0 (or NaN, unknown)";
  if (rd->output != RTF_RAYDATA_PLANE && rd->output != RTF_RAYDATA_SPHERE &&
      rd->output != RTF_RAYDATA_FRONT)
    return "output surface kind is not plane, sphere or front";
  if (rd->output == RTF_RAYDATA_SPHERE &&
      !(isfinite(rd->sphere_radius_mm) && rd->sphere_radius_mm > 0 &&
        isfinite(rd->sphere_centre_mm)))
    return "an output sphere needs a finite radius > 0 and a finite centre";
  if (isinf(rd->plan.max_height_mm) || rd->plan.max_height_mm < 0)
    return "plan max_height_mm must be finite and >= 0 (or NaN, unknown)";
  if (isinf(rd->plan.margin) || rd->plan.margin < 0)
    return "plan margin must be finite and >= 0 (or NaN, unknown)";
  if (rd->name && !rd_name_ok(rd->name))
    return "lens name is empty, has blanks at an end, a control character or invalid UTF-8";
  return NULL;
}

int rtf_raydata_check(const rtf_raydata *rd, rtf_error *err) {
  if (!rd) return rtf_error_set(err, RTF_EINVAL, "ray data set is NULL");
  const char *why = meta_problem(rd);
  if (why) return rtf_error_set(err, RTF_EINVAL, "ray data set: %s", why);
  if (rd->in.n != rd->n || rd->out.n != rd->n)
    return rtf_error_set(err, RTF_EINVAL, "ray data set: in.n %zu and out.n %zu differ from n %zu",
                         rd->in.n, rd->out.n, rd->n);
  if (rd->n > rd->cap || (rd->n && !rd->pass))
    return rtf_error_set(err, RTF_EINVAL, "ray data set: %zu rays but room for %zu", rd->n,
                         rd->cap);
  double *c[12];
  rd_columns(rd, c);
  for (size_t i = 0; i < rd->n; i++) {
    double v[12];
    for (int j = 0; j < 12; j++) v[j] = c[j][i];
    if (rd->pass[i] > 1)
      return rtf_error_set(err, RTF_EINVAL, "ray %zu: pass flag %u is not 0 or 1", i,
                           (unsigned)rd->pass[i]);
    why = ray_problem(v, rd->pass[i], rd->height[i], rd->failed_have_input, i,
                      i ? rd->height[i - 1] : 0, i ? c[1][i - 1] : 0);
    if (why) return rtf_error_set(err, RTF_EINVAL, "ray %zu: %s", i, why);
  }
  size_t nh = rd->n ? (size_t)rd->height[rd->n - 1] + 1 : 0;
  if (rd->nheights != nh)
    return rtf_error_set(err, RTF_EINVAL, "ray data set: nheights %zu but the rays have %zu",
                         rd->nheights, nh);
  if (rd->plan.heights) {
    /* A plan is a promise of every ray of every height (raydata.h). */
    size_t per = rtf_raydata_plan_rays_per_height(&rd->plan);
    size_t want = per && rd->plan.heights <= SIZE_MAX / per ? per * rd->plan.heights : 0;
    if (rd->nheights != rd->plan.heights || rd->n != want)
      return rtf_error_set(err, RTF_EINVAL,
                           "ray data set: %zu rays in %zu field heights, but its plan says %zu "
                           "heights of %zu rays (%zu rays)",
                           rd->n, rd->nheights, rd->plan.heights, per, want);
  }
  return RTF_OK;
}

int rtf_raydata_height_range(const rtf_raydata *rd, size_t h, size_t *begin, size_t *end,
                             rtf_error *err) {
  if (h >= rd->nheights)
    return rtf_error_set(err, RTF_ERANGE, "height index %zu: the data set has %zu heights", h,
                         rd->nheights);
  /* First ray with height >= key, for key = h and h + 1. */
  size_t lo = 0, hi = rd->n;
  while (lo < hi) {
    size_t mid = lo + (hi - lo) / 2;
    if (rd->height[mid] < h) lo = mid + 1; else hi = mid;
  }
  *begin = lo;
  hi = rd->n;
  while (lo < hi) {
    size_t mid = lo + (hi - lo) / 2;
    if (rd->height[mid] <= h) lo = mid + 1; else hi = mid;
  }
  *end = lo;
  return RTF_OK;
}

size_t rtf_raydata_count_pass(const rtf_raydata *rd) {
  size_t k = 0;
  for (size_t i = 0; i < rd->n; i++) k += rd->pass[i];
  return k;
}

int rtf_raydata_load(const char *path, rtf_raydata **rd, rtf_error *err) {
  *rd = NULL;
  char *data;
  size_t len;
  int st = rtf_read_file(path, &data, &len, err);
  if (st != RTF_OK) return st;
  if (len >= 8 && memcmp(data, rd_bin_magic, 8) == 0)
    st = rtf_raydata_parse_bin(data, len, path, rd, err);
  else
    st = rtf_raydata_parse_text(data, len, path, rd, err);
  rtf_free(data);
  return st;
}

/* ------------------------------------------------------------------------ */
