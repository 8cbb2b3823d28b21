/* test_raydata.c: ray data sets: invariants, Zemax-macro text and binary
 * formats (round trips bit for bit, every malformed input refused with
 * file:line), and generation from the exact tracer. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#include "rtf.h"
#include "tcheck.h"

/* Bitwise equality of two doubles (NaN == NaN, 0 != -0). */
static int same_bits(double a, double b) { return memcmp(&a, &b, sizeof a) == 0; }

static void columns_of(const rtf_raydata *rd, const double *c[12]) {
  const rtf_raybatch *b[2] = {&rd->in, &rd->out};
  for (int k = 0; k < 2; k++) {
    c[6 * k] = b[k]->ox;
    c[6 * k + 1] = b[k]->oy;
    c[6 * k + 2] = b[k]->oz;
    c[6 * k + 3] = b[k]->dx;
    c[6 * k + 4] = b[k]->dy;
    c[6 * k + 5] = b[k]->dz;
  }
}

/* Every ray and every metadata number identical, bit for bit. */
static void assert_same_set(const rtf_raydata *a, const rtf_raydata *b) {
  ck_assert_uint_eq(a->n, b->n);
  ck_assert_uint_eq(a->nheights, b->nheights);
  ck_assert_int_eq(a->failed_have_input, b->failed_have_input);
  const double *ca[12], *cb[12];
  columns_of(a, ca);
  columns_of(b, cb);
  for (size_t i = 0; i < a->n; i++) {
    for (int j = 0; j < 12; j++) {
      if (!same_bits(ca[j][i], cb[j][i]) && !(isnan(ca[j][i]) && isnan(cb[j][i])))
        ck_abort_msg("ray %zu column %d: %.17g != %.17g", i, j, ca[j][i], cb[j][i]);
    }
    ck_assert_uint_eq(a->pass[i], b->pass[i]);
    ck_assert_uint_eq(a->height[i], b->height[i]);
  }
  if (a->name || b->name) ck_assert_str_eq(a->name, b->name);
  ck_assert(same_bits(a->thickness_mm, b->thickness_mm) || (isnan(a->thickness_mm) && isnan(b->thickness_mm)));
  ck_assert(same_bits(a->planeoffsetinput_mm, b->planeoffsetinput_mm));
  ck_assert(same_bits(a->planeoffsetoutput_mm, b->planeoffsetoutput_mm));
  ck_assert_int_eq(a->output, b->output);
  if (a->output == RTF_RAYDATA_SPHERE) {
    ck_assert(same_bits(a->sphere_radius_mm, b->sphere_radius_mm));
    ck_assert(same_bits(a->sphere_centre_mm, b->sphere_centre_mm));
  }
  ck_assert(same_bits(a->wavelength_nm, b->wavelength_nm));
  ck_assert_uint_eq(a->plan.heights, b->plan.heights);
  ck_assert_uint_eq(a->plan.rings, b->plan.rings);
  ck_assert_uint_eq(a->plan.angle_factor, b->plan.angle_factor);
  ck_assert(same_bits(a->plan.max_height_mm, b->plan.max_height_mm));
  ck_assert(same_bits(a->plan.margin, b->plan.margin));
  ck_assert(same_bits(a->plan.film_distance_mm, b->plan.film_distance_mm));
  ck_assert(same_bits(a->plan.film_radius_mm, b->plan.film_radius_mm));
}

/* A random double with a wide exponent range, including awkward values:
 * -0, subnormals, values whose shortest form needs 17 digits. */
static double awkward(rtf_rng *r) {
  double u = rtf_rng_uniform(r);
  switch (rtf_rng_next(r) % 8) {
  case 0: return -0.0;
  case 1: return 4.9406564584124654e-324 * (1 + (double)(rtf_rng_next(r) % 1000));
  case 2: return 1.0 / 3.0 * (u - 0.5);
  case 3: return ldexp(u - 0.5, (int)(rtf_rng_next(r) % 2000) - 1000);
  default: return (u - 0.5) * 40;
  }
}

/* A synthetic data set: 5 heights, passing and failing rays, awkward numbers
 * everywhere a number may be, and every metadata field set; 40 rays a height,
 * as its plan says (1 + 13 x 2 x 3 / 2). */
static rtf_raydata *synthetic(int failed_have_input, rtf_raydata_surface kind) {
  rtf_raydata *rd;
  ck_assert_int_eq(rtf_raydata_new(0, &rd, NULL), RTF_OK);
  rtf_rng r;
  rtf_rng_seed(&r, 2022, 13);
  rd->failed_have_input = failed_have_input;
  ck_assert_int_eq(rtf_raydata_set_name(rd, "Double Gauss 28° (test)", NULL), RTF_OK);
  rd->thickness_mm = 1.0 / 7.0 + 60;
  rd->planeoffsetinput_mm = 0.1;
  rd->planeoffsetoutput_mm = -0.0;
  rd->output = kind;
  if (kind == RTF_RAYDATA_SPHERE) {
    rd->sphere_radius_mm = 2.0 / 3.0;
    rd->sphere_centre_mm = -1e-300;
  }
  rd->wavelength_nm = 587.5618;
  rd->plan.heights = 5;
  rd->plan.rings = 2;
  rd->plan.angle_factor = 13;
  rd->plan.max_height_mm = M_PI;
  rd->plan.margin = 0.05;
  for (size_t h = 0; h < 5; h++) {
    double y = h * M_PI / 4;
    for (int k = 0; k < 40; k++) {
      double in[6], out[6];
      in[0] = h == 2 ? -0.0 : 0.0;
      in[1] = y;
      in[2] = -0.1;
      for (int j = 3; j < 6; j++) in[j] = awkward(&r);
      for (int j = 0; j < 6; j++) out[j] = awkward(&r);
      int pass = (k % 3) != 1;
      if (!pass && !failed_have_input) in[3] = in[4] = in[5] = NAN;
      ck_assert_int_eq(rtf_raydata_append(rd, in, pass ? out : NULL, h, NULL), RTF_OK);
    }
  }
  ck_assert_int_eq(rtf_raydata_check(rd, NULL), RTF_OK);
  return rd;
}

static char tmpdir[64];

static const char *tmpfile_path(const char *name) {
  static char buf[128];
  snprintf(buf, sizeof buf, "%s/%s", tmpdir, name);
  return buf;
}

START_TEST(text_round_trip_bit_for_bit) {
  for (int variant = 0; variant < 3; variant++) {
    rtf_raydata_surface kind = variant == 0 ? RTF_RAYDATA_PLANE
                               : variant == 1 ? RTF_RAYDATA_SPHERE : RTF_RAYDATA_FRONT;
    rtf_raydata *a = synthetic(variant != 1, kind), *b, *c;
    rtf_error e;
    char path[128];
    strcpy(path, tmpfile_path("a.txt"));
    ck_assert_int_eq(rtf_raydata_write_text(a, path, &e), RTF_OK);
    ck_assert_int_eq(rtf_raydata_load(path, &b, &e), RTF_OK);
    assert_same_set(a, b);
    /* Writing what was read gives the same bytes: err and Count are derived. */
    char path2[128];
    strcpy(path2, tmpfile_path("b.txt"));
    ck_assert_int_eq(rtf_raydata_write_text(b, path2, &e), RTF_OK);
    char *t1, *t2;
    size_t l1, l2;
    ck_assert_int_eq(rtf_read_file(path, &t1, &l1, &e), RTF_OK);
    ck_assert_int_eq(rtf_read_file(path2, &t2, &l2, &e), RTF_OK);
    ck_assert_uint_eq(l1, l2);
    ck_assert(memcmp(t1, t2, l1) == 0);
    /* The same file with CRLF line ends reads the same. */
    char *crlf = malloc(2 * l1);
    size_t k = 0;
    for (size_t i = 0; i < l1; i++) {
      if (t1[i] == '\n') crlf[k++] = '\r';
      crlf[k++] = t1[i];
    }
    ck_assert_int_eq(rtf_raydata_parse_text(crlf, k, "crlf", &c, &e), RTF_OK);
    assert_same_set(a, c);
    free(crlf);
    rtf_free(t1);
    rtf_free(t2);
    rtf_raydata_free(a);
    rtf_raydata_free(b);
    rtf_raydata_free(c);
    unlink(path);
    unlink(path2);
  }
}
END_TEST

START_TEST(binary_round_trip_bit_for_bit) {
  rtf_raydata *a = synthetic(1, RTF_RAYDATA_SPHERE), *b;
  rtf_error e;
  const char *path = tmpfile_path("a.rays");
  ck_assert_int_eq(rtf_raydata_write_bin(a, path, &e), RTF_OK);
  ck_assert_int_eq(rtf_raydata_load(path, &b, &e), RTF_OK);
  assert_same_set(a, b);
  /* Size is exactly header + name + 101 bytes per ray. */
  char *data;
  size_t len;
  ck_assert_int_eq(rtf_read_file(path, &data, &len, &e), RTF_OK);
  ck_assert_uint_eq(len, 136 + strlen(a->name) + a->n * 101);
  /* Doubles are little-endian: the ray count sits at byte 16. */
  ck_assert_uint_eq((unsigned char)data[16], a->n & 0xff);
  rtf_free(data);
  rtf_raydata_free(a);
  rtf_raydata_free(b);
  unlink(path);
}
END_TEST

/* A set of rays from a film disc keeps it through both formats (text: two
 * more plan items; binary: version 2, 16 more header bytes); a set without
 * one is written as before (binary version 1, 136 header bytes). A text plan
 * with one of the two items is refused. */
START_TEST(film_plan_round_trips) {
  rtf_raydata *a = synthetic(1, RTF_RAYDATA_PLANE), *b;
  rtf_error e;
  a->plan.film_distance_mm = 67.768;
  a->plan.film_radius_mm = 21.633307652783937;
  char paths[2][160];
  snprintf(paths[0], sizeof paths[0], "%s", tmpfile_path("f.txt")); /* tmpfile_path's buffer is static */
  snprintf(paths[1], sizeof paths[1], "%s", tmpfile_path("f.rays"));
  ck_assert_int_eq(rtf_raydata_write_text(a, paths[0], &e), RTF_OK);
  ck_assert_int_eq(rtf_raydata_write_bin(a, paths[1], &e), RTF_OK);
  for (int k = 0; k < 2; k++) {
    ck_assert_msg(rtf_raydata_load(paths[k], &b, &e) == RTF_OK, "%s", e.msg);
    assert_same_set(a, b);
    rtf_raydata_free(b);
  }
  char *data;
  size_t len;
  ck_assert_int_eq(rtf_read_file(paths[1], &data, &len, &e), RTF_OK);
  ck_assert_uint_eq(len, 152 + strlen(a->name) + a->n * 101);
  ck_assert_uint_eq((unsigned char)data[8], 2);
  rtf_free(data);
  a->plan.film_radius_mm = 0;
  ck_assert_int_eq(rtf_raydata_write_bin(a, paths[1], &e), RTF_OK);
  ck_assert_int_eq(rtf_read_file(paths[1], &data, &len, &e), RTF_OK);
  ck_assert_uint_eq(len, 136 + strlen(a->name) + a->n * 101);
  ck_assert_uint_eq((unsigned char)data[8], 1);
  rtf_free(data);
  const char *half = "# plan: heights 1 rings 0 angle_factor 18 film_radius_mm 5\n"
                     "Count x y z dx dy dz x' y' z' dx' dy' dz' err\n"
                     "1 0 0 0 0 0 1 0 0 0 0 0 1 0\n";
  ck_assert_int_eq(rtf_raydata_parse_text(half, strlen(half), "half.txt", &b, &e), RTF_EPARSE);
  ck_assert_ptr_nonnull(strstr(e.msg, "film_distance_mm and film_radius_mm come together"));
  rtf_raydata_free(a);
  unlink(paths[0]);
  unlink(paths[1]);
}
END_TEST

START_TEST(zemax_dump_with_crlf_parses) {
  rtf_raydata *rd;
  rtf_error e;
  ck_assert_int_eq(rtf_raydata_load(tcheck_srcpath("tests/data/rays/zemax-crlf.txt"), &rd, &e),
                   RTF_OK);
  ck_assert_uint_eq(rd->n, 6);
  ck_assert_uint_eq(rd->nheights, 2);
  ck_assert_uint_eq(rtf_raydata_count_pass(rd), 4);
  ck_assert_int_eq(rd->failed_have_input, 0); /* the dump kept no direction */
  ck_assert(isnan(rd->thickness_mm) && isnan(rd->wavelength_nm) && !rd->name);
  ck_assert(isnan(rd->planeoffsetinput_mm) && rd->plan.heights == 0);
  ck_assert_double_eq(rd->in.dx[1], 0.1);
  ck_assert_double_eq(rd->out.dz[2], 0.99874921777190895);
  ck_assert_double_eq(rd->in.oy[4], 1.5);
  ck_assert(isnan(rd->in.dx[4]) && isnan(rd->out.ox[5]));
  ck_assert_uint_eq(rd->height[3], 1);
  size_t b, en;
  ck_assert_int_eq(rtf_raydata_height_range(rd, 1, &b, &en, &e), RTF_OK);
  ck_assert_uint_eq(b, 3);
  ck_assert_uint_eq(en, 6);
  ck_assert_int_eq(rtf_raydata_height_range(rd, 2, &b, &en, &e), RTF_ERANGE);
  rtf_raydata_free(rd);
}
END_TEST

/* Malformed text: each case gives RTF_EPARSE and a message with file:line
 * (and the field, where there is one). */
static const struct {
  const char *text;
  const char *needle; /* must occur in the message */
} bad_text[] = {
    {"", "bad.txt: empty file"},
    {"# lens: x\n", "bad.txt: no header line"},
    {"\n\n", "no header"},
    {"1 0 0 0 0 0 1 0 0 0 0 0 1 0\n", "bad.txt:1: expected the header"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz'\n", "bad.txt:1: expected the header"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 0 0 0 0 1 0 0 0 0 0 1\n",
     "bad.txt:2: field 8 (x')"}, /* a 13-field row whose outputs are numbers */
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 0 0 0 0 1 0 0 0\n",
     "bad.txt:2: 10 fields"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 0 0 0 0 1 0 0 0 0 0 1 0 7\n",
     "bad.txt:2: more than 14 fields"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 0 0 0 0 1 0 0 0 0 0 1 0\n2 0 0 0",
     "bad.txt:3: truncated last row"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 0 0 0 abc 1 0 0 0 0 0 1 0\n",
     "bad.txt:2: field 6 (dy): 'abc' is not a number"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 0 0 0 0 1 0 0 0 0 0 1,5 0\n",
     "bad.txt:2: field 13 (dz'): '1,5'"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 0 0 0 0 1 0 NaN 0 0 0 1 0\n",
     "bad.txt:2: field 9 (y')"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 0 0 0 0 inf 0 0 0 0 0 1 0\n",
     "bad.txt:2: field 7 (dz)"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 0 0 0 0 1 0 0 0 0 0 1 1e999\n",
     "bad.txt:2: field 14 (err): '1e999' is not a number"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 NaN 0 NaN NaN NaN NaN NaN NaN NaN NaN NaN\n",
     "bad.txt:2: field 3 (y)"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 1 0 0.1 NaN NaN NaN NaN NaN NaN NaN NaN\n",
     "bad.txt:2: fields 5-7"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 1 0 0 0 1 NaN NaN NaN NaN NaN NaN\n"
     "2 0 1 0 NaN NaN NaN NaN NaN NaN NaN NaN NaN\n",
     "bad.txt:3: vignetted ray without an input direction"},
    {"# failed_rays: with_input\nCount x y z dx dy dz x' y' z' dx' dy' dz' err\n"
     "1 0 1 0 NaN NaN NaN NaN NaN NaN NaN NaN NaN\n",
     "bad.txt:3: vignetted ray without"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n# late\n", "bad.txt:2: '#' line below"},
    {"# thickness_mm: 1\n# thickness_mm: 2\n", "bad.txt:2: # thickness_mm: given twice"},
    {"# wavelength_nm: -5\n", "bad.txt:1: # wavelength_nm"},
    {"# wavelength_nm: nan\n", "bad.txt:1: # wavelength_nm"},
    {"# output: cylinder\n", "bad.txt:1: # output"},
    {"# output: sphere -1 0\n", "bad.txt:1: # output: sphere radius"},
    {"# plan: heights 51 rings 30\n", "bad.txt:1: # plan: needs"},
    {"# plan: heights 5.5 rings 30 angle_factor 18\n", "bad.txt:1: # plan: heights '5.5'"},
    {"# plan: heights 5 rings 30 angle_factor 18 colour 3\n", "bad.txt:1: # plan: unknown item"},
    {"# failed_rays: maybe\n", "bad.txt:1: # failed_rays"},
    {"# lens:   \n", "bad.txt:1: # lens: empty"},
    {"\xff\xfe" "C\0o\0u\0n\0t\0", "bad.txt:1: UTF-16"},
    {"\xfe\xff\0C\0o", "bad.txt:1: UTF-16"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n1 0 0\0 0", "bad.txt:2: NUL byte"},
    {"# lens: caf\xe9\n", "bad.txt:1: byte 0xe9 at column 12 is not valid UTF-8"},
    {"# a\rCount x\r", "bad.txt:1: carriage return at column 4"},
    {"Count x y z dx dy dz x' y' z' dx' dy' dz' err\n"
     "1 0 0 0 0 0 1 0 0 0 0 0 1 0\n2 0 1 0 0 0 1 0 0 0 0 0 1 0\n3 0 0 0 0 0 1 0 0 0 0 0 1 0\n"
     "4 0 1 0 0 0 1 0 0 0 0 0 1 0\n", "bad.txt:4:"}, /* y = 0, 1, 0: back to an old height is fine, */
};

START_TEST(malformed_text_refused_with_file_line) {
  size_t n = sizeof bad_text / sizeof bad_text[0];
  for (size_t k = 0; k < n - 1; k++) {
    rtf_raydata *rd = (rtf_raydata *)1;
    rtf_error e;
    rtf_error_clear(&e);
    size_t len = strlen(bad_text[k].text);
    /* The two UTF-16 and the NUL case hold NUL bytes: give their full size. */
    if (bad_text[k].text[0] == '\xff') len = 12;
    if (bad_text[k].text[0] == '\xfe') len = 5;
    if (strstr(bad_text[k].needle, "NUL")) len = strlen(bad_text[k].text) + 3;
    int st = rtf_raydata_parse_text(bad_text[k].text, len, "bad.txt", &rd, &e);
    if (st != RTF_EPARSE || !strstr(e.msg, bad_text[k].needle))
      ck_abort_msg("case %zu: status %d, message '%s', expected '%s'", k, st, e.msg,
                   bad_text[k].needle);
    ck_assert_ptr_null(rd);
    ck_assert_int_eq(e.status, RTF_EPARSE);
  }
  /* The last case is valid: rays of a height need only be consecutive, so
   * y = 0, 1, 0, 1 is four heights. */
  rtf_raydata *rd;
  ck_assert_int_eq(rtf_raydata_parse_text(bad_text[n - 1].text, strlen(bad_text[n - 1].text),
                                          "ok.txt", &rd, NULL), RTF_OK);
  ck_assert_uint_eq(rd->nheights, 4);
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(metadata_lines_read) {
  const char *t = "# raytransfer ray data set\n# a comment: with a colon\n# lens: Tessar 1\n"
                  "# thickness_mm: 12.5\n# planeoffsetinput_mm: 5\n# planeoffsetoutput_mm: 0.25\n"
                  "# output: sphere 30 -2\n# wavelength_nm: 450\n"
                  "# plan: rings 1 heights 2 angle_factor 1 max_height_mm 4.5\n"
                  "Count x y z dx dy dz x' y' z' dx' dy' dz' err\n"
                  "1 0 0 -5 0 0 1 0 0 0.25 0 0 1 0\n"
                  "2 0 0 -5 0 0.1 0.99498743710661997 0 0 0.25 0 0 1 0\n"
                  "3 0 4.5 -5 0 0 1 0 0 0.25 0 0 1 0\n"
                  "4 0 4.5 -5 0 0.1 0.99498743710661997 0 0 0.25 0 0 1 0\n";
  rtf_raydata *rd;
  rtf_error e;
  ck_assert_int_eq(rtf_raydata_parse_text(t, strlen(t), "m.txt", &rd, &e), RTF_OK);
  ck_assert_str_eq(rd->name, "Tessar 1");
  ck_assert_double_eq(rd->thickness_mm, 12.5);
  ck_assert_double_eq(rd->planeoffsetinput_mm, 5);
  ck_assert_double_eq(rd->planeoffsetoutput_mm, 0.25);
  ck_assert_int_eq(rd->output, RTF_RAYDATA_SPHERE);
  ck_assert_double_eq(rd->sphere_radius_mm, 30);
  ck_assert_double_eq(rd->sphere_centre_mm, -2);
  ck_assert_double_eq(rd->wavelength_nm, 450);
  ck_assert_uint_eq(rd->plan.heights, 2);
  ck_assert_uint_eq(rd->plan.rings, 1);
  ck_assert_uint_eq(rd->plan.angle_factor, 1);
  ck_assert_double_eq(rd->plan.max_height_mm, 4.5);
  ck_assert(isnan(rd->plan.margin));
  rtf_raydata_free(rd);
}
END_TEST


/* The text writer's own %.17g formatting (a fast exact path for the usual
 * range) gives the very bytes printf gives, for values spread over every
 * magnitude, near powers of ten, at the edges of the fast range, and with
 * few significant bits (where the 17th digit is a rounding tie). */
START_TEST(text_numbers_are_printf_g17) {
  rtf_raydata *rd;
  ck_assert_int_eq(rtf_raydata_new(0, &rd, NULL), RTF_OK);
  rtf_rng r;
  rtf_rng_seed(&r, 17, 17);
  const double edges[] = {1e-6, 1e15, 9.9999999999999990e14, 0.99999999999999989, 1e-5,
                          9.9999999999999995e-7, 1e-4, 0.001, 1, 10, 123456789012345.67,
                          5e-324, 1.7976931348623157e308, 0.1, 1.0 / 3, 2.0 / 3, 0.5};
  const size_t nedge = sizeof edges / sizeof edges[0];
  for (size_t i = 0; i < 60000; i++) {
    double in[6] = {0, 0, 0, 0, 0, 1}, out[6];
    for (int j = 0; j < 6; j++) {
      uint64_t u = rtf_rng_next(&r);
      double v;
      switch (u % 5) {
      case 0: v = edges[(u >> 8) % nedge] * (1 + ((u >> 16) % 3 - 1.0) * 2.2e-16); break;
      case 1: v = ldexp((double)(u >> 11), (int)((u >> 3) % 120) - 110); break;
      case 2: /* few significant bits: ties in the last digit */
        v = ldexp((double)((u >> 40) | 1), (int)((u >> 5) % 100) - 80); break;
      case 3: v = pow(10.0, (double)((int)((u >> 4) % 30) - 10)) * (1 + (double)(u >> 52) * 1e-16); break;
      default: v = (rtf_rng_uniform(&r) - 0.5) * ldexp(1, (int)(u % 80) - 40); break;
      }
      if (!isfinite(v)) v = edges[(u >> 8) % nedge]; /* DBL_MAX scaled up */
      out[j] = (u >> 63) ? -v : v;
    }
    ck_assert_int_eq(rtf_raydata_append(rd, in, out, 0, NULL), RTF_OK);
  }
  char *buf = NULL;
  size_t len = 0;
  FILE *fp = open_memstream(&buf, &len);
  ck_assert_int_eq(rtf_raydata_print_text(rd, fp, NULL), RTF_OK);
  fclose(fp);
  char *line = strstr(buf, "\nCount ");
  ck_assert_ptr_nonnull(line);
  line = strchr(line + 1, '\n') + 1;
  const double *c[12];
  columns_of(rd, c);
  for (size_t i = 0; i < rd->n; i++) {
    char *end = strchr(line, '\n');
    ck_assert_ptr_nonnull(end);
    *end = '\0';
    char *save, *tok = strtok_r(line, " ", &save);
    for (int j = 0; j < 12; j++) {
      tok = strtok_r(NULL, " ", &save);
      char want[40];
      snprintf(want, sizeof want, "%.17g", c[j][i]);
      if (strcmp(tok, want)) ck_abort_msg("ray %zu column %d: wrote '%s', printf gives '%s'", i, j, tok, want);
    }
    line = end + 1;
  }
  free(buf);
  rtf_raydata_free(rd);
}
END_TEST

/* A valid binary image of the synthetic set, for corrupting. */
static unsigned char *bin_image(size_t *len) {
  rtf_raydata *a = synthetic(1, RTF_RAYDATA_PLANE);
  const char *path = tmpfile_path("c.rays");
  ck_assert_int_eq(rtf_raydata_write_bin(a, path, NULL), RTF_OK);
  char *data;
  ck_assert_int_eq(rtf_read_file(path, &data, len, NULL), RTF_OK);
  unlink(path);
  rtf_raydata_free(a);
  return (unsigned char *)data;
}

static void expect_bin_error(const unsigned char *d, size_t len, const char *needle) {
  rtf_raydata *rd = (rtf_raydata *)1;
  rtf_error e;
  rtf_error_clear(&e);
  int st = rtf_raydata_parse_bin(d, len, "bad.rays", &rd, &e);
  if (st != RTF_EPARSE || !strstr(e.msg, needle))
    ck_abort_msg("status %d, message '%s', expected '%s'", st, e.msg, needle);
  ck_assert_ptr_null(rd);
}

START_TEST(malformed_binary_refused) {
  size_t len;
  unsigned char *d = bin_image(&len);
  unsigned char *c = malloc(len);
  expect_bin_error(d, 0, "bad.rays: empty");
  /* Every truncation is refused, not read short. */
  for (size_t k = 1; k < len; k += (k < 200 ? 1 : 97)) {
    rtf_raydata *rd = (rtf_raydata *)1;
    rtf_error e;
    ck_assert_int_eq(rtf_raydata_parse_bin(d, k, "t.rays", &rd, &e), RTF_EPARSE);
    ck_assert_ptr_null(rd);
  }
  expect_bin_error(d, len - 1, "bytes of ray data, but 200 rays need");
  memcpy(c, d, len); c[1] = 'X';
  expect_bin_error(c, len, "bad magic");
  memcpy(c, d, len); c[8] = 3; /* versions 1 and 2 are read */
  expect_bin_error(c, len, "byte 8: format version 3");
  memcpy(c, d, len); c[12] = 1; c[13] = 2; c[14] = 3; c[15] = 4;
  expect_bin_error(c, len, "byte 12: byte-order check 0x04030201");
  memcpy(c, d, len); c[16] ^= 1; /* ray count 201 */
  expect_bin_error(c, len, "201 rays need");
  memcpy(c, d, len); c[24] = 4; /* height groups */
  expect_bin_error(c, len, "nheights 4 but the rays have 5");
  memcpy(c, d, len); c[56] = 3;
  expect_bin_error(c, len, "output surface kind 3");
  memcpy(c, d, len); c[60] = 2;
  expect_bin_error(c, len, "failed-rays flag 2");
  memcpy(c, d, len); c[80 + 7] |= 0x80; /* wavelength -587.5618 */
  expect_bin_error(c, len, "wavelength_nm");
  /* First double of the output dz column of ray 0 (a passing ray) -> NaN. */
  size_t namelen = d[128];
  size_t col = 136 + namelen + (size_t)11 * 200 * 8;
  memcpy(c, d, len); c[col + 7] = 0x7f; c[col + 6] = 0xf8;
  expect_bin_error(c, len, "ray 0: a passing ray needs twelve finite numbers");
  /* A pass flag of 2. */
  memcpy(c, d, len); c[136 + namelen + 12 * 200 * 8] = 2;
  expect_bin_error(c, len, "ray 0: pass flag 2");
  /* A height index that jumps. */
  size_t hcol = 136 + namelen + 12 * 200 * 8 + 200;
  memcpy(c, d, len); c[hcol + 4 * 199] = 9;
  expect_bin_error(c, len, "ray 199: height index");
  free(c);
  rtf_free(d);
}
END_TEST

START_TEST(append_keeps_invariants) {
  rtf_raydata *rd;
  rtf_error e;
  ck_assert_int_eq(rtf_raydata_new(1, &rd, &e), RTF_OK);
  double in[6] = {0, 1, 0, 0, 0, 1}, out[6] = {0, 0, 0, 0, 0, 1};
  ck_assert_int_eq(rtf_raydata_append(rd, in, out, 1, &e), RTF_EINVAL); /* must start at 0 */
  ck_assert_ptr_nonnull(strstr(e.msg, "ray 0: height index"));
  ck_assert_int_eq(rtf_raydata_append(rd, in, out, 0, &e), RTF_OK);
  in[1] = 2;
  ck_assert_int_eq(rtf_raydata_append(rd, in, out, 0, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "input y differs"));
  in[1] = 1;
  ck_assert_int_eq(rtf_raydata_append(rd, in, out, 1, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "different input y"));
  out[3] = INFINITY;
  ck_assert_int_eq(rtf_raydata_append(rd, in, out, 0, &e), RTF_EINVAL);
  in[3] = NAN; /* failed_have_input is set by default */
  ck_assert_int_eq(rtf_raydata_append(rd, in, NULL, 0, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "finite input direction"));
  in[3] = 0;
  for (int k = 0; k < 100; k++) ck_assert_int_eq(rtf_raydata_append(rd, in, NULL, 0, &e), RTF_OK);
  ck_assert_uint_eq(rd->n, 101);
  ck_assert_uint_eq(rtf_raydata_count_pass(rd), 1);
  ck_assert_int_eq(rtf_raydata_set_name(rd, "a\nb", &e), RTF_EINVAL);
  rd->wavelength_nm = -1;
  ck_assert_int_eq(rtf_raydata_write_text(rd, tmpfile_path("never.txt"), &e), RTF_EINVAL);
  ck_assert_int_eq(access(tmpfile_path("never.txt"), F_OK), -1);
  rtf_raydata_free(rd);
  rtf_raydata_free(NULL);
}
END_TEST

/* Make allocation N fail for N = 0, 1, ...: the reader returns RTF_ENOMEM
 * (never a half-built set) until it succeeds. */
START_TEST(allocation_failures_reported) {
  size_t len;
  char *text;
  rtf_raydata *a = synthetic(1, RTF_RAYDATA_PLANE);
  const char *path = tmpfile_path("d.txt");
  ck_assert_int_eq(rtf_raydata_write_text(a, path, NULL), RTF_OK);
  ck_assert_int_eq(rtf_read_file(path, &text, &len, NULL), RTF_OK);
  unlink(path);
  int ok = 0;
  for (long n = 0; n < 100 && !ok; n++) {
    rtf_raydata *rd = NULL;
    rtf_error e;
    rtf_alloc_fail_after(n);
    int st = rtf_raydata_parse_text(text, len, "d.txt", &rd, &e);
    rtf_alloc_fail_after(-1);
    if (st == RTF_OK) {
      assert_same_set(a, rd);
      ok = 1;
    } else {
      ck_assert_int_eq(st, RTF_ENOMEM);
      ck_assert_ptr_null(rd);
    }
    rtf_raydata_free(rd);
  }
  ck_assert(ok);
  /* The same for the binary reader. */
  const char *bpath = tmpfile_path("d.bin");
  ck_assert_int_eq(rtf_raydata_write_bin(a, bpath, NULL), RTF_OK);
  rtf_free(text);
  ck_assert_int_eq(rtf_read_file(bpath, &text, &len, NULL), RTF_OK);
  unlink(bpath);
  ok = 0;
  for (long n = 0; n < 100 && !ok; n++) {
    rtf_raydata *rd = NULL;
    rtf_error e;
    rtf_alloc_fail_after(n);
    int st = rtf_raydata_parse_bin(text, len, "d.bin", &rd, &e);
    rtf_alloc_fail_after(-1);
    if (st == RTF_OK) {
      assert_same_set(a, rd);
      ok = 1;
    } else {
      ck_assert_int_eq(st, RTF_ENOMEM);
      ck_assert_ptr_null(rd);
    }
    rtf_raydata_free(rd);
  }
  ck_assert(ok);
  rtf_free(text);
  rtf_raydata_free(a);
}
END_TEST

/* A header and no rows is an empty data set, not an error: it writes and
 * reads back as such in both formats. */
START_TEST(empty_set_round_trips) {
  const char *t = "Count x y z dx dy dz x' y' z' dx' dy' dz' err\r\n";
  rtf_raydata *rd, *b;
  ck_assert_int_eq(rtf_raydata_parse_text(t, strlen(t), "e.txt", &rd, NULL), RTF_OK);
  ck_assert_uint_eq(rd->n, 0);
  ck_assert_uint_eq(rd->nheights, 0);
  const char *path = tmpfile_path("e.bin");
  ck_assert_int_eq(rtf_raydata_write_bin(rd, path, NULL), RTF_OK);
  ck_assert_int_eq(rtf_raydata_load(path, &b, NULL), RTF_OK);
  assert_same_set(rd, b);
  rtf_raydata_free(b);
  ck_assert_int_eq(rtf_raydata_write_text(rd, path, NULL), RTF_OK);
  ck_assert_int_eq(rtf_raydata_load(path, &b, NULL), RTF_OK);
  assert_same_set(rd, b);
  unlink(path);
  rtf_raydata_free(b);
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(plan_counts) {
  rtf_raydata_plan p;
  rtf_raydata_plan_default(&p);
  ck_assert_uint_eq(p.heights, 51);
  /* 1 + 18 (1 + 2 + ... + 30) = 8371 per height, 426,921 in all (paper: ~427,000). */
  ck_assert_uint_eq(rtf_raydata_plan_rays_per_height(&p), 8371);
  p.rings = 0;
  ck_assert_uint_eq(rtf_raydata_plan_rays_per_height(&p), 1);
  p.rings = SIZE_MAX / 2;
  ck_assert_uint_eq(rtf_raydata_plan_rays_per_height(&p), 0); /* overflow */
}
END_TEST


/* --- generation ---------------------------------------------------------- */

static rtf_lens *load_lens(const char *name) {
  rtf_lens *L;
  rtf_error e;
  if (rtf_lens_load(name, &L, &e) != RTF_OK) ck_abort_msg("%s", e.msg);
  return L;
}

static rtf_raydata *generate(const rtf_lens *L, const rtf_raydata_plan *plan) {
  rtf_tracer *tr;
  rtf_error e;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, &e), RTF_OK);
  rtf_raydata *rd;
  if (rtf_raydata_generate(tr, plan, &rd, &e) != RTF_OK) ck_abort_msg("%s", e.msg);
  rtf_tracer_free(tr);
  return rd;
}

/* A small plan (11 heights, 10 rings: 10,901 rays) keeps the test fast; the
 * algorithm is the same at the paper's 51 x 30. */
static void small_plan(rtf_raydata_plan *p) {
  rtf_raydata_plan_default(p);
  p->heights = 11;
  p->rings = 10;
}

static void count_progress(void *user, size_t done, size_t total) {
  size_t *calls = user;
  calls[0]++;
  ck_assert_uint_le(done, total);
  calls[1] = done;
  calls[2] = total;
}

/* The tangent (dx/dz, dy/dz) of input ray i. */
static void tangent_of(const rtf_raydata *rd, size_t i, double *tx, double *ty) {
  *tx = rd->in.dx[i] / rd->in.dz[i];
  *ty = rd->in.dy[i] / rd->in.dz[i];
}

static int trace_tangent(const rtf_tracer *tr, double y, double z0, double tx, double ty) {
  double s = 1 / sqrt(1 + tx * tx + ty * ty);
  rtf_ray in = {{0, y, z0}, {tx * s, ty * s, s}}, out;
  return rtf_tracer_trace(tr, &in, &out, NULL) == RTF_RAY_PASS;
}

/* Nothing that passes was missed: at every height, dense rings 1.05 and 1.1
 * times the outermost ring (which lies on the sampled ellipse) fail entirely,
 * while a ring at half its size passes in part (so the check is not vacuous).
 * The ellipse is read back from the rays: centre = the first ray of a height,
 * a from the outer ring's theta = 0 ray, b from its theta = pi/2 ray. Above
 * the largest height nothing passes: a scan of the tangent plane over
 * [-1, 1]^2 on a (scan + 1)^2 grid (spacing 0.005 to 0.01, finer than the
 * pupils of the paper's lenses a little below that height) at 1.001 times it. */
static void nothing_missed(const rtf_raydata *rd, const rtf_tracer *tr, size_t rings,
                           size_t factor, int dense, int scan) {
  size_t per = 1 + factor * rings * (rings + 1) / 2, nouter = factor * rings;
  double z0 = rd->in.oz[0];
  ck_assert_uint_eq(nouter % 4, 0);
  for (size_t k = 0; k < rd->nheights; k++) {
    size_t b = k * per, outer = b + per - nouter;
    double cx, cy, ax, ay, bx, by;
    tangent_of(rd, b, &cx, &cy);
    tangent_of(rd, outer, &ax, &ay);
    tangent_of(rd, outer + nouter / 4, &bx, &by);
    double a = ax, bb = by - cy, y = rd->in.oy[b];
    ck_assert_double_eq_tol(cx, 0, 1e-15);
    ck_assert_double_eq_tol(ay, cy, 1e-12);
    size_t inner_pass = 0;
    for (int j = 0; j < dense; j++) {
      double th = 2 * M_PI * j / dense;
      for (int s = 1; s <= 2; s++) {
        double rho = 1 + 0.05 * s;
        if (trace_tangent(tr, y, z0, a * rho * cos(th), cy + bb * rho * sin(th)))
          ck_abort_msg("%s: height %zu (y %g): a ray at rho %g, theta %g passes outside the "
                       "sampled pupil", rd->name, k, y, rho, th);
      }
      inner_pass += trace_tangent(tr, y, z0, 0.5 * a * cos(th), cy + 0.5 * bb * sin(th));
    }
    ck_assert_uint_gt(inner_pass, 0);
  }
  double ymax = rd->plan.max_height_mm;
  for (int i = 0; i <= scan; i++)
    for (int j = 0; j <= scan; j++)
      if (trace_tangent(tr, ymax * 1.001, z0, -1 + 2.0 * i / scan, -1 + 2.0 * j / scan))
        ck_abort_msg("%s: a ray passes at 1.001 x the max height %g", rd->name, ymax);
}

START_TEST(generated_set_is_what_the_lens_does) {
  rtf_lens *L = load_lens("dgauss28deg");
  rtf_raydata_plan plan;
  small_plan(&plan);
  plan.heights = 51; /* the paper's heights; 10 rings instead of 30 for speed */
  size_t calls[3] = {0};
  plan.progress = count_progress;
  plan.progress_user = calls;
  rtf_raydata *rd = generate(L, &plan);
  const size_t per = 1 + 18 * 10 * 11 / 2;
  /* Counts are as the plan says. */
  ck_assert_uint_eq(rd->n, 51 * per);
  ck_assert_uint_eq(rd->nheights, 51);
  ck_assert_uint_eq(calls[0], 102);
  ck_assert_uint_eq(calls[1], 102);
  ck_assert_uint_eq(calls[2], 102);
  ck_assert_int_eq(rd->failed_have_input, 1);
  ck_assert_double_eq(rd->thickness_mm, L->thickness);
  ck_assert_double_eq(rd->wavelength_nm, 550);
  ck_assert_uint_eq(rd->plan.rings, 10);
  double ymax = rd->plan.max_height_mm;
  /* The paper's Zemax data for this lens reach 22 mm (its ray-pass file):
   * the last passing height of the real lens lies close above. */
  ck_assert(ymax > 21 && ymax < 25);

  rtf_tracer *tr;
  rtf_output o = {RTF_OUTPUT_PLANE, L->thickness, 0};
  ck_assert_int_eq(rtf_tracer_new(L, 550, &o, &tr, NULL), RTF_OK);
  size_t npass = 0;
  for (size_t i = 0; i < rd->n; i++) {
    size_t k = i / per;
    ck_assert_uint_eq(rd->height[i], k);
    ck_assert(rd->in.ox[i] == 0 && rd->in.oz[i] == 0);
    /* Evenly spaced; the last exactly at the maximum (where the pupil of
     * this lens is a sliver, the test that finds it most easily missed). */
    ck_assert(rd->in.oy[i] == (k == 50 ? ymax : ymax * (double)k / 50));
    double dn = rd->in.dx[i] * rd->in.dx[i] + rd->in.dy[i] * rd->in.dy[i] +
                rd->in.dz[i] * rd->in.dz[i];
    ck_assert_double_eq_tol(dn, 1, 1e-15); /* a few ulps: rounding of a normalised vector */
    /* A fresh scalar trace agrees on pass/fail and, for passing rays, on the
     * output (1e-12 mm: the batch kernel may order the same arithmetic
     * differently; see test_trace batch_equals_scalar). */
    rtf_ray in = {{rd->in.ox[i], rd->in.oy[i], rd->in.oz[i]},
                  {rd->in.dx[i], rd->in.dy[i], rd->in.dz[i]}}, out;
    int st = rtf_tracer_trace(tr, &in, &out, NULL);
    ck_assert_int_eq(st == RTF_RAY_PASS, rd->pass[i]);
    if (rd->pass[i]) {
      npass++;
      ck_assert_double_eq_tol(rd->out.ox[i], out.o[0], 1e-12 * 100);
      ck_assert_double_eq_tol(rd->out.oy[i], out.o[1], 1e-12 * 100);
      ck_assert_double_eq_tol(rd->out.oz[i], out.o[2] - L->thickness, 1e-12 * 100);
      ck_assert_double_eq_tol(rd->out.dy[i], out.d[1], 1e-13);
    }
  }
  ck_assert_uint_gt(npass, rd->n / 2);
  ck_assert_uint_lt(npass, rd->n);

  nothing_missed(rd, tr, 10, 18, 1000, 400);
  /* The sliver at the largest height is sampled, not skipped. */
  size_t lastpass = 0;
  for (size_t i = 50 * per; i < rd->n; i++) lastpass += rd->pass[i];
  ck_assert_uint_gt(lastpass, per / 5); /* 42% here: a lens-shaped sliver in its ellipse */

  /* Reading back gives identical numbers, text and binary. */
  rtf_raydata *t, *bset;
  char p1[128], p2[128];
  strcpy(p1, tmpfile_path("gen.txt"));
  strcpy(p2, tmpfile_path("gen.bin"));
  ck_assert_int_eq(rtf_raydata_write_text(rd, p1, NULL), RTF_OK);
  ck_assert_int_eq(rtf_raydata_write_bin(rd, p2, NULL), RTF_OK);
  ck_assert_int_eq(rtf_raydata_load(p1, &t, NULL), RTF_OK);
  ck_assert_int_eq(rtf_raydata_load(p2, &bset, NULL), RTF_OK);
  assert_same_set(rd, t);
  assert_same_set(rd, bset);
  unlink(p1);
  unlink(p2);
  rtf_raydata_free(t);
  rtf_raydata_free(bset);

  /* Generation is deterministic, whatever the number of threads. */
  plan.progress = NULL;
#ifdef _OPENMP
  int threads = omp_get_max_threads();
  omp_set_num_threads(threads > 1 ? 1 : 3);
#endif
  rtf_raydata *again = generate(L, &plan);
#ifdef _OPENMP
  omp_set_num_threads(threads);
#endif
  assert_same_set(rd, again);
  rtf_raydata_free(again);

  rtf_tracer_free(tr);
  rtf_raydata_free(rd);
  rtf_lens_free(L);
}
END_TEST

/* The same coverage on all six paper lenses (small plans). */
static const char *const six[] = {"dgauss28deg", "inversetelephoto", "petzval",
                                  "cooke40deg", "tessar", "wideangle200deg"};

START_TEST(generated_pupils_cover_every_lens) {
  rtf_lens *L = load_lens(six[_i]);
  rtf_raydata_plan plan;
  rtf_raydata_plan_default(&plan);
  plan.heights = 6;
  plan.rings = 6;
  plan.angle_factor = 6;
  rtf_raydata *rd = generate(L, &plan);
  ck_assert_uint_eq(rd->n, 6 * (1 + 6 * 21));
  rtf_tracer *tr;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, NULL), RTF_OK);
  nothing_missed(rd, tr, 6, 6, 500, 200);
  rtf_tracer_free(tr);
  rtf_raydata_free(rd);
  rtf_lens_free(L);
}
END_TEST

/* Output surfaces: every passing ray ends on the surface asked for (output
 * frame: z from the scene-side vertex). */
START_TEST(generated_output_surfaces) {
  rtf_lens *L = load_lens("wideangle200deg");
  rtf_raydata_plan plan;
  small_plan(&plan);
  plan.heights = 5;
  plan.rings = 6;
  plan.output = RTF_RAYDATA_FRONT;
  rtf_raydata *rd = generate(L, &plan);
  /* The front surface: file radius R > 0, centre R behind the vertex. */
  double R = L->surf[0].radius;
  size_t np = 0;
  for (size_t i = 0; i < rd->n; i++) {
    if (!rd->pass[i]) continue;
    np++;
    double x = rd->out.ox[i], y = rd->out.oy[i], z = rd->out.oz[i];
    /* 1e-9 mm: rounding of a sphere intersection at R ~ 24 mm. */
    ck_assert_double_eq_tol(sqrt(x * x + y * y + (z + R) * (z + R)), R, 1e-9);
  }
  ck_assert_uint_gt(np, 0);
  ck_assert_int_eq(rd->output, RTF_RAYDATA_FRONT);
  rtf_raydata_free(rd);

  plan.output = RTF_RAYDATA_SPHERE;
  plan.sphere_radius_mm = 30;
  plan.sphere_centre_mm = -2;
  rd = generate(L, &plan);
  np = 0;
  for (size_t i = 0; i < rd->n; i++) {
    if (!rd->pass[i]) continue;
    np++;
    double x = rd->out.ox[i], y = rd->out.oy[i], z = rd->out.oz[i] + 2;
    ck_assert_double_eq_tol(sqrt(x * x + y * y + z * z), 30, 1e-9);
  }
  ck_assert_uint_gt(np, 0);
  ck_assert_double_eq(rd->sphere_radius_mm, 30);
  rtf_raydata_free(rd);

  /* An input offset moves the input plane toward the film. */
  plan.output = RTF_RAYDATA_PLANE;
  plan.input_offset_mm = 0.5;
  plan.output_offset_mm = 1.5;
  plan.max_height_mm = 0.4;
  rd = generate(L, &plan);
  for (size_t i = 0; i < rd->n; i++) {
    ck_assert(rd->in.oz[i] == -0.5);
    if (rd->pass[i]) ck_assert_double_eq_tol(rd->out.oz[i], 1.5, 1e-12);
  }
  ck_assert(rd->in.oy[rd->n - 1] == 0.4);
  rtf_raydata_free(rd);
  rtf_lens_free(L);
}
END_TEST

/* The outermost ring of height k: its ellipse (centre ty, half-axes in tx, ty). */
static void outer_ellipse(const rtf_raydata *rd, size_t k, double *cy, double *a, double *b) {
  size_t per = rtf_raydata_plan_rays_per_height(&rd->plan), m = rd->plan.angle_factor * rd->plan.rings;
  double x1 = 0, y0 = INFINITY, y1 = -INFINITY;
  for (size_t i = (k + 1) * per - m; i < (k + 1) * per; i++) {
    double tx = rd->in.dx[i] / rd->in.dz[i], ty = rd->in.dy[i] / rd->in.dz[i];
    x1 = fmax(x1, fabs(tx));
    y0 = fmin(y0, ty);
    y1 = fmax(y1, ty);
  }
  *cy = 0.5 * (y0 + y1);
  *a = x1;
  *b = 0.5 * (y1 - y0);
}

/* Rays from a film disc only (plan.film_radius_mm, what rtf choose samples):
 * on the axis the pupil is then the disc's own cone, a circle of tangent
 * radius R / D (D the film's distance from the input plane) when the lens
 * passes all of it, widened by the margin; at every height, each ray from a
 * film point within R that the lens passes lies inside the height's grid;
 * and without the restriction the axis sees a wider pupil (the cone binds). */
START_TEST(generated_film_disc_is_the_sensors) {
  rtf_lens *L = load_lens("dgauss28deg");
  rtf_raydata_plan p;
  small_plan(&p);
  double film;
  ck_assert_int_eq(rtf_lens_focus(L, 550, 1000, &film, NULL), RTF_OK);
  p.film_distance_mm = film;
  p.film_radius_mm = 5;
  p.max_height_mm = 8;
  rtf_raydata *rd = generate(L, &p);
  ck_assert_double_eq(rd->plan.film_radius_mm, 5);
  double cy, a, b, t = 5 / film * (1 + p.margin);
  outer_ellipse(rd, 0, &cy, &a, &b);
  /* The boundary is bisected to 1e-6 of its distance and found along 128
   * directions, whose hull of a circle reaches its radius at the vertices
   * (two of which lie on the tx and ty axes): 1e-5 of the radius. */
  ck_assert_double_le(fabs(a - t), 1e-5 * t);
  ck_assert_double_le(fabs(b - t), 1e-5 * t);
  ck_assert_double_le(fabs(cy), 1e-5 * t);
  /* Film points on a 41 x 41 grid over the disc, toward each height's input
   * point: the grid of that height holds every one the lens passes (its
   * ellipse, to rounding). */
  rtf_tracer *tr;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, NULL), RTF_OK);
  size_t passed = 0;
  for (size_t k = 0; k < rd->nheights; k++) {
    size_t b0, b1;
    ck_assert_int_eq(rtf_raydata_height_range(rd, k, &b0, &b1, NULL), RTF_OK);
    double y = rd->in.oy[b0];
    outer_ellipse(rd, k, &cy, &a, &b);
    for (int i = 0; i < 41; i++)
      for (int j = 0; j < 41; j++) {
        double fx = 5 * (i / 20.0 - 1), fy = 5 * (j / 20.0 - 1);
        if (fx * fx + fy * fy > 25) continue;
        double tx = -fx / film, ty = (y - fy) / film, s = 1 / sqrt(tx * tx + ty * ty + 1);
        rtf_ray in = {{0, y, 0}, {tx * s, ty * s, s}}, out;
        if (rtf_tracer_trace(tr, &in, &out, NULL) != RTF_RAY_PASS) continue;
        passed++;
        double u = tx / a, v = (ty - cy) / b;
        ck_assert_msg(u * u + v * v <= 1 + 1e-9, "height %zu: film point (%g, %g) outside the grid (%g)", k, fx,
                      fy, u * u + v * v);
      }
  }
  ck_assert_uint_gt(passed, 1000);
  rtf_tracer_free(tr);
  rtf_raydata_free(rd);
  /* The whole pupil on the axis: wider than the cone by more than the margin. */
  small_plan(&p);
  p.max_height_mm = 8;
  rd = generate(L, &p);
  outer_ellipse(rd, 0, &cy, &a, &b);
  ck_assert_double_gt(a, 1.2 * t);
  rtf_raydata_free(rd);
  rtf_lens_free(L);
}
END_TEST

/* The largest angle (degrees) from the normal at which a passing ray of rd
 * leaves the Tessar's surface 2 (file order: its second element's scene-side
 * face, radius -74.2 mm, glass n 1.6233 to air), and the data set's rays the
 * lens reflects there. The ray just after surface 2 comes from the lens cut
 * there (surfaces 2..7, same vertices: the sensor-side one stays at z = 0)
 * traced to its front surface; the normal is the sphere's, in closed form. */
static double tessar_exit_angle(const rtf_lens *L, const rtf_raydata *rd, size_t *tir) {
  rtf_surface sub[6];
  for (int i = 0; i < 6; i++) sub[i] = L->surf[2 + i];
  rtf_lens *L2;
  rtf_tracer *t2, *tr;
  ck_assert_int_eq(rtf_lens_new(sub, 6, "tessar-rear", &L2, NULL), RTF_OK);
  rtf_output front = {RTF_OUTPUT_FRONT, L2->thickness, 0};
  ck_assert_int_eq(rtf_tracer_new(L2, 550, &front, &t2, NULL), RTF_OK);
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, NULL), RTF_OK);
  /* file radius R: centre at the vertex's z minus R (lens.h, trace.c) */
  double cz = L2->thickness - L->surf[2].radius, worst = 0;
  *tir = 0;
  for (size_t i = 0; i < rd->n; i++) {
    rtf_ray in = {{rd->in.ox[i], rd->in.oy[i], rd->in.oz[i]}, {rd->in.dx[i], rd->in.dy[i], rd->in.dz[i]}}, out;
    int surf;
    if (!rd->pass[i]) {
      *tir += rtf_tracer_trace(tr, &in, &out, &surf) == RTF_RAY_TIR && surf == 2;
      continue;
    }
    ck_assert_int_eq(rtf_tracer_trace(t2, &in, &out, NULL), RTF_RAY_PASS);
    double nx = out.o[0], ny = out.o[1], nz = out.o[2] - cz, nn = sqrt(nx * nx + ny * ny + nz * nz);
    double c = fabs(nx * out.d[0] + ny * out.d[1] + nz * out.d[2]) / nn;
    worst = fmax(worst, acos(fmin(c, 1)) * 180 / M_PI);
  }
  rtf_tracer_free(tr);
  rtf_tracer_free(t2);
  rtf_lens_free(L2);
  return worst;
}

/* Why rtf choose samples only the sensor's rays. The Tessar's whole pupil
 * (every ray its rear aperture passes from input heights up to 9.4 mm)
 * holds rays that leave surface 2 more than 75 degrees from its normal,
 * next to rays it reflects totally there: near grazing the exit angle turns
 * as 1 / cos of itself, unbounded at reflection, which the polynomials do
 * not follow (dense 11 over the whole pupil: 25 um position RMS held out).
 * Rays from a 52 mm film disc at a 1 m focus (its image height at 50 %
 * relative illumination), the grid's margin included, stay below 60 degrees
 * and none is reflected (the same dense 11: 0.01 um). */
START_TEST(tessar_sensor_rays_stay_clear_of_grazing) {
  rtf_lens *L = load_lens("tessar");
  rtf_raydata_plan p;
  small_plan(&p);
  rtf_raydata *rd = generate(L, &p);
  size_t tir;
  double whole = tessar_exit_angle(L, rd, &tir);
  ck_assert_double_gt(whole, 75);
  ck_assert_uint_gt(tir, 0);
  rtf_raydata_free(rd);
  small_plan(&p);
  ck_assert_int_eq(rtf_lens_focus(L, 550, 1000, &p.film_distance_mm, NULL), RTF_OK);
  p.film_radius_mm = 52;
  p.max_height_mm = 8.7; /* what those rays reach at the input plane (rtf choose) */
  rd = generate(L, &p);
  double sensor = tessar_exit_angle(L, rd, &tir);
  ck_assert_double_lt(sensor, 60);
  ck_assert_uint_eq(tir, 0);
  rtf_raydata_free(rd);
  rtf_lens_free(L);
}
END_TEST

START_TEST(generation_refuses_bad_plans) {
  rtf_lens *L = load_lens("dgauss28deg");
  rtf_tracer *tr;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, NULL), RTF_OK);
  rtf_raydata_plan p;
  rtf_raydata *rd = (rtf_raydata *)1;
  rtf_error e;
  small_plan(&p);
  p.heights = 0;
  ck_assert_int_eq(rtf_raydata_generate(tr, &p, &rd, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "0 field heights"));
  ck_assert_ptr_null(rd);
  small_plan(&p);
  p.margin = -1;
  ck_assert_int_eq(rtf_raydata_generate(tr, &p, &rd, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "margin -1"));
  small_plan(&p);
  p.output = RTF_RAYDATA_SPHERE;
  p.sphere_radius_mm = 0;
  p.sphere_centre_mm = 0;
  ck_assert_int_eq(rtf_raydata_generate(tr, &p, &rd, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "sphere radius 0"));
  small_plan(&p);
  p.input_offset_mm = NAN;
  ck_assert_int_eq(rtf_raydata_generate(tr, &p, &rd, &e), RTF_EINVAL);
  small_plan(&p);
  p.film_radius_mm = -1;
  ck_assert_int_eq(rtf_raydata_generate(tr, &p, &rd, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "film radius -1"));
  small_plan(&p);
  p.film_radius_mm = 5;
  p.film_distance_mm = 0; /* the film on the input plane: no ray direction */
  ck_assert_int_eq(rtf_raydata_generate(tr, &p, &rd, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "film distance 0"));
  small_plan(&p);
  p.rings = SIZE_MAX / 4;
  ck_assert_int_eq(rtf_raydata_generate(tr, &p, &rd, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "too many rays"));
  /* Allocation failures give RTF_ENOMEM and nothing else, until it works. */
  small_plan(&p);
  p.heights = 2;
  p.rings = 2;
  p.max_height_mm = 5;
  int ok = 0;
  for (long n = 0; n < 60 && !ok; n++) {
    rd = NULL;
    rtf_alloc_fail_after(n);
    int st = rtf_raydata_generate(tr, &p, &rd, &e);
    rtf_alloc_fail_after(-1);
    if (st == RTF_OK) ok = 1;
    else ck_assert_int_eq(st, RTF_ENOMEM);
    rtf_raydata_free(rd);
  }
  ck_assert(ok);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
}
END_TEST

START_TEST(set_shorter_than_its_plan_refused) {
  /* A text set cut at a line end reads row by row like a whole one; its
   * "# plan:" line says how many rays it must hold (heights x (1 + f R (R +
   * 1) / 2)), so a set cut after any whole row, at a height's end or inside
   * one, is refused by name instead of fitting fewer heights than it says. */
  rtf_lens *L = load_lens("petzval");
  rtf_raydata_plan p;
  rtf_raydata_plan_default(&p);
  p.heights = 11;
  p.rings = 3;
  rtf_raydata *rd = generate(L, &p);
  size_t per = rtf_raydata_plan_rays_per_height(&p);
  ck_assert_uint_eq(per, 109);
  ck_assert_uint_eq(rd->n, 11 * per);
  char *text = NULL;
  size_t len = 0;
  FILE *fp = open_memstream(&text, &len);
  ck_assert_int_eq(rtf_raydata_print_text(rd, fp, NULL), RTF_OK);
  fclose(fp);
  rtf_raydata *back;
  rtf_error e;
  ck_assert_msg(rtf_raydata_parse_text(text, len, "whole.txt", &back, &e) == RTF_OK, "%s", e.msg);
  rtf_raydata_free(back);
  const char *head = strstr(text, "\nCount ");
  ck_assert_ptr_nonnull(head);
  const size_t keep[] = {5 * per, 5 * per + 17, 11 * per - 1};
  for (size_t k = 0; k < 3; k++) {
    /* the end of row keep[k] (the line end included) */
    const char *q = strchr(head + 1, '\n');
    for (size_t r = 0; r < keep[k]; r++) q = strchr(q + 1, '\n');
    size_t cut = (size_t)(q - text) + 1;
    back = (rtf_raydata *)1;
    ck_assert_int_eq(rtf_raydata_parse_text(text, cut, "cut.txt", &back, &e), RTF_EPARSE);
    ck_assert_ptr_null(back);
    char want[128];
    snprintf(want, sizeof want, "cut.txt: %zu rays in %zu field heights, but its '# plan:' line says 11 heights",
             keep[k], keep[k] / per + (keep[k] % per != 0));
    ck_assert_msg(strstr(e.msg, want), "'%s' lacks '%s'", e.msg, want);
    ck_assert_int_eq(rtf_raydata_parse_text(text, cut, "cut.txt", &back, NULL), RTF_EPARSE);
  }
  free(text);
  rtf_raydata_free(rd);
  rtf_lens_free(L);
}
END_TEST

int main(void) {
  /* One scratch folder, made before Check forks the tests. */
  strcpy(tmpdir, "/tmp/rtf-raydata-XXXXXX");
  if (!mkdtemp(tmpdir)) return 99;
  Suite *s = suite_create("raydata");
  TCase *tc = tcase_create("formats");
  tcase_set_timeout(tc, 900); /* timing never decides a test (see Makefile.am) */
  tcase_add_test(tc, text_round_trip_bit_for_bit);
  tcase_add_test(tc, binary_round_trip_bit_for_bit);
  tcase_add_test(tc, film_plan_round_trips);
  tcase_add_test(tc, zemax_dump_with_crlf_parses);
  tcase_add_test(tc, malformed_text_refused_with_file_line);
  tcase_add_test(tc, metadata_lines_read);
  tcase_add_test(tc, malformed_binary_refused);
  tcase_add_test(tc, append_keeps_invariants);
  tcase_add_test(tc, allocation_failures_reported);
  tcase_add_test(tc, plan_counts);
  tcase_add_test(tc, empty_set_round_trips);
  tcase_add_test(tc, text_numbers_are_printf_g17);
  suite_add_tcase(s, tc);
  TCase *tg = tcase_create("generate");
  tcase_set_timeout(tg, 900);
  tcase_add_test(tg, generated_set_is_what_the_lens_does);
  tcase_add_loop_test(tg, generated_pupils_cover_every_lens, 0, 6);
  tcase_add_test(tg, generated_output_surfaces);
  tcase_add_test(tg, generated_film_disc_is_the_sensors);
  tcase_add_test(tg, tessar_sensor_rays_stay_clear_of_grazing);
  tcase_add_test(tg, generation_refuses_bad_plans);
  tcase_add_test(tg, set_shorter_than_its_plan_refused);
  suite_add_tcase(s, tg);
  int rc = tcheck_run(s);
  rmdir(tmpdir);
  return rc;
}
