/* test_lens.c: loading, validation and paraxial analysis of prescriptions,
 * against analytic optics and the published cross-check values. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rtf.h"
#include "tcheck.h"

static rtf_lens *load(const char *name) {
  rtf_lens *L = NULL;
  rtf_error e;
  int st = rtf_lens_load(name, &L, &e);
  ck_assert_msg(st == RTF_OK, "%s: %s", name, e.msg);
  return L;
}

/* EFL / BFL cross-check values from tests/reference/README.md (an independent
 * real-ray trace, given to 4 significant digits, so half a unit of the last
 * digit is the tolerance). */
static const struct {
  const char *name;
  double efl, bfl, tol_efl, tol_bfl;
} xcheck[] = {
    {"dgauss28deg", 99.57, 57.52, 0.005, 0.005},      {"cooke40deg", 49.99, 42.40, 0.005, 0.005},
    {"tessar", 100.03, 91.25, 0.005, 0.005},          {"petzval", 99.89, 15.20, 0.005, 0.005},
    {"inversetelephoto", 0.942, 1.194, 0.0005, 0.0005}, {"wideangle200deg", 0.854, 2.010, 0.0005, 0.0005},
};

START_TEST(six_lenses_match_cross_check) {
  rtf_lens *L = load(xcheck[_i].name);
  rtf_paraxial p;
  rtf_error e;
  ck_assert_int_eq(rtf_lens_paraxial(L, 550, &p, &e), RTF_OK);
  ck_assert_double_eq_tol(p.efl_mm, xcheck[_i].efl, xcheck[_i].tol_efl);
  ck_assert_double_eq_tol(p.bfl_mm, xcheck[_i].bfl, xcheck[_i].tol_bfl);
  ck_assert(p.fnumber > 0.5 && p.fnumber < 20);
  ck_assert(p.entrance_pupil_diameter_mm > 0 && p.exit_pupil_diameter_mm > 0);
  ck_assert_uint_eq(p.stop_surface, L->stop);
  ck_assert(L->surf[L->stop].is_stop);
  /* The stop row's ior 0 is resolved to the medium before it. */
  ck_assert(L->surf[L->stop].ior > 0);
  rtf_lens_free(L);
}
END_TEST

/* A singlet of index n, radii R1, R2, centre thickness d, stop in front. */
static rtf_lens *singlet(double n, double R1, double R2, double d) {
  rtf_surface s[3] = {
      {.radius = 0, .thickness = 1, .ior = 0, .semi_aperture = 2},
      {.radius = R1, .thickness = d, .ior = n, .semi_aperture = 5},
      {.radius = R2, .thickness = 50, .ior = 1, .semi_aperture = 5},
  };
  rtf_lens *L;
  rtf_error e;
  ck_assert_int_eq(rtf_lens_new(s, 3, "singlet", &L, &e), RTF_OK);
  return L;
}

START_TEST(thick_singlet_lensmaker) {
  const double n = 1.5, R1 = 60, R2 = -40, d = 6;
  rtf_lens *L = singlet(n, R1, R2, d);
  rtf_paraxial p;
  ck_assert_int_eq(rtf_lens_paraxial(L, 550, &p, NULL), RTF_OK);
  /* Lensmaker's equation with thickness (exact in paraxial optics). */
  double P = (n - 1) * (1 / R1 - 1 / R2 + (n - 1) * d / (n * R1 * R2));
  ck_assert_double_eq_tol(p.efl_mm, 1 / P, 1e-9);
  /* Back focal distance: f (1 - (n-1) d / (n R1)). */
  ck_assert_double_eq_tol(p.bfl_mm, (1 / P) * (1 - (n - 1) * d / (n * R1)), 1e-9);
  /* The front focal distance counts from the scene-side vertex: the stop, 1 mm
   * in front of the first glass surface. */
  ck_assert_double_eq_tol(p.ffl_mm, (1 / P) * (1 + (n - 1) * d / (n * R2)) - 1, 1e-9);
  /* Stop 1 mm in front of a lens, seen from the scene: it is its own entrance
   * pupil (nothing in front of it), at z = track, diameter 4. */
  ck_assert_double_eq_tol(p.entrance_pupil_z_mm, L->thickness, 1e-12);
  ck_assert_double_eq_tol(p.entrance_pupil_diameter_mm, 4, 1e-12);
  ck_assert_double_eq_tol(p.fnumber, (1 / P) / 4, 1e-9);
  rtf_lens_free(L);
}
END_TEST

START_TEST(thin_lens_focus) {
  /* Thin lens (d = 1e-6 mm): 1/o + 1/i = 1/f to ~d/f relative. */
  rtf_lens *L = singlet(1.5, 100, -100, 1e-6);
  rtf_paraxial p;
  ck_assert_int_eq(rtf_lens_paraxial(L, 550, &p, NULL), RTF_OK);
  double f = p.efl_mm, film, o = 1000;
  ck_assert_double_eq_tol(f, 100, 1e-5);
  ck_assert_int_eq(rtf_lens_focus(L, 550, o, &film, NULL), RTF_OK);
  /* Object distances count from the scene-side vertex, the stop 1 mm in front. */
  ck_assert_double_eq_tol(film, 1 / (1 / f - 1 / (o + 1)), 1e-5);
  ck_assert_int_eq(rtf_lens_focus(L, 550, INFINITY, &film, NULL), RTF_OK);
  ck_assert_double_eq_tol(film, p.bfl_mm, 1e-12);
  /* An object inside the focal length has a virtual image. */
  rtf_error e;
  ck_assert_int_eq(rtf_lens_focus(L, 550, 50, &film, &e), RTF_ERANGE);
  ck_assert_ptr_nonnull(strstr(e.msg, "virtual"));
  rtf_lens_free(L);
}
END_TEST

START_TEST(dgauss_film_distance_of_paper) {
  /* The paper focuses Double Gauss at 1 m with the film 67.768 mm behind the
   * sensor-side vertex (tests/reference/README.md); 3 decimals given. */
  rtf_lens *L = load("dgauss28deg");
  double film;
  ck_assert_int_eq(rtf_lens_focus(L, 550, 1000, &film, NULL), RTF_OK);
  ck_assert_double_eq_tol(film, 67.768, 0.0005);
  rtf_lens_free(L);
}
END_TEST

START_TEST(dat_equals_json) {
  rtf_lens *J = load("dgauss28deg");
  char buf[4096];
  size_t k = (size_t)snprintf(buf, sizeof buf, "# radius thickness ior aperture\n");
  for (size_t i = 0; i < J->nsurf; i++) {
    const rtf_surface *s = &J->surf[i];
    k += (size_t)snprintf(buf + k, sizeof buf - k, "%.17g\t%.17g %.17g %.17g\r\n", s->radius,
                          s->thickness, s->is_stop ? 0.0 : s->ior, 2 * s->semi_aperture);
  }
  rtf_lens *D;
  rtf_error e;
  ck_assert_int_eq(rtf_lens_parse_dat(buf, k, "mem.dat", &D, &e), RTF_OK);
  rtf_paraxial pj, pd;
  rtf_lens_paraxial(J, 550, &pj, NULL);
  rtf_lens_paraxial(D, 550, &pd, NULL);
  ck_assert_double_eq(pj.efl_mm, pd.efl_mm);
  ck_assert_double_eq(pj.bfl_mm, pd.bfl_mm);
  ck_assert_uint_eq(D->stop, J->stop);
  rtf_lens_free(J);
  rtf_lens_free(D);
}
END_TEST

START_TEST(abbe_dispersion) {
  rtf_surface s[3] = {
      {.radius = 0, .thickness = 1, .ior = 0, .semi_aperture = 2},
      {.radius = 50, .thickness = 5, .ior = 1.5168, .abbe = 64.17, .semi_aperture = 5},
      {.radius = -50, .thickness = 40, .ior = 1, .semi_aperture = 5},
  };
  rtf_lens *L;
  ck_assert_int_eq(rtf_lens_new(s, 3, "bk7", &L, NULL), RTF_OK);
  ck_assert_double_eq(rtf_lens_ior(L, 1, 550), 1.5168);
  /* The Abbe number's definition: (n - 1) / (n_F - n_C), to rounding. */
  double dn = rtf_lens_ior(L, 1, 486.1) - rtf_lens_ior(L, 1, 656.3);
  ck_assert_double_eq_tol((1.5168 - 1) / dn, 64.17, 1e-9);
  ck_assert(rtf_lens_ior(L, 1, 450) > rtf_lens_ior(L, 1, 650)); /* normal dispersion */
  ck_assert_double_eq(rtf_lens_ior(L, 2, 450), 1.0);          /* air has no Abbe number */
  rtf_lens_free(L);
}
END_TEST

/* Bad input: each case, its status, and a piece of the message it must carry. */
static const struct {
  const char *text;
  int dat;
  int status;
  const char *msg;
} bad[] = {
    {"", 0, RTF_EPARSE, "empty"},
    {"   \n", 1, RTF_EPARSE, "no surface rows"},
    {"{\"surfaces\": [ {\"radius\": 1", 0, RTF_EPARSE, "bad.json:1:"},
    {"{\"surfaces\": []}", 0, RTF_EPARSE, "empty"},
    {"[1,2]", 0, RTF_EPARSE, "not a JSON object"},
    {"{\"surfaces\": [{\"radius\": \"x\", \"thickness\": 1, \"ior\": 1, \"semi_aperture\": 1}]}", 0,
     RTF_EPARSE, "surfaces[0].radius: not a number"},
    {"{\"surfaces\": [{\"radius\": 10, \"ior\": 1.5, \"semi_aperture\": 1}]}", 0, RTF_EPARSE,
     "surfaces[0]: missing \"thickness\""},
    {"{\"surfaces\": [{\"radius\": 10, \"thickness\": 1, \"ior\": 1.5, \"semi_aperture\": 1}]}", 0,
     RTF_EINVAL, "no aperture stop"},
    {"{\"surfaces\": [{\"radius\": 0, \"thickness\": 1, \"ior\": 0, \"semi_aperture\": 1},"
     "{\"radius\": 10, \"thickness\": 1, \"ior\": 1.5, \"semi_aperture\": -2.1}]}",
     0, RTF_EINVAL, "surfaces[1]: semi_aperture -2.1 must be positive"},
    {"{\"surfaces\": [{\"radius\": 0, \"thickness\": 1, \"ior\": 0, \"semi_aperture\": 1},"
     "{\"radius\": 10, \"thickness\": 1, \"ior\": 0, \"semi_aperture\": 2}]}",
     0, RTF_EINVAL, "surfaces[1]: ior 0 must be positive"},
    {"0 1 0 2\n10 1 1.5 0\n", 1, RTF_EINVAL, "bad.dat:2: surface 1: semi_aperture 0"},
    {"0 1 0 2\n10 1 -1.5 4\n", 1, RTF_EINVAL, "bad.dat:2: surface 1: ior -1.5"},
    {"0 1 0 2\n10 1 1.5\n", 1, RTF_EPARSE, "bad.dat:2: 3 fields"},
    {"0 1 0 2\n10 1 abc 4\n", 1, RTF_EPARSE, "bad.dat:2: field 3: 'abc' is not a number"},
    {"0 1 0 2\n10 nan 1.5 4\n", 1, RTF_EPARSE, "bad.dat:2: field 2: nan is not a finite"},
    {"0 1 0 2\n10 1 1.5 4 60 7 8\n", 1, RTF_EPARSE, "bad.dat:2: 6 fields"},
    {"0 1 0 2\n0 1 0 2\n", 1, RTF_EINVAL, "exactly one stop"},
    {"0 1 0 2\n2 1 1.5 8\n", 1, RTF_EINVAL, "exceeds |radius|"},
    {"\xff\xfe" "0\0 \0" "1\0", 1, RTF_EPARSE, "UTF-16"},
    {"0 1 0 2\n1 \0 1", 1, RTF_EPARSE, "bad.dat:2: NUL byte"},
};

START_TEST(bad_input_messages) {
  rtf_lens *L = (rtf_lens *)1;
  rtf_error e = {0};
  const char *t = bad[_i].text;
  size_t len = strlen(t);
  if (strstr(bad[_i].msg, "UTF-16")) len = 8;
  if (strstr(bad[_i].msg, "NUL")) len = 12;
  int st = bad[_i].dat ? rtf_lens_parse_dat(t, len, "bad.dat", &L, &e)
                       : rtf_lens_parse_json(t, len, "bad.json", &L, &e);
  ck_assert_msg(st == bad[_i].status, "case %d: status %d (%s)", _i, st, e.msg);
  ck_assert_msg(strstr(e.msg, bad[_i].msg) != NULL, "case %d: message '%s' lacks '%s'", _i, e.msg,
                bad[_i].msg);
  ck_assert_ptr_null(L);
}
END_TEST

START_TEST(resolve_names) {
  char *p;
  rtf_error e;
  ck_assert_int_eq(rtf_lens_resolve("dgauss28deg", &p, &e), RTF_OK);
  ck_assert_ptr_nonnull(strstr(p, "dgauss28deg.json"));
  rtf_free(p);
  ck_assert_int_eq(rtf_lens_resolve("no-such-lens", &p, &e), RTF_EIO);
  ck_assert_ptr_nonnull(strstr(e.msg, "no-such-lens"));
  ck_assert_ptr_null(p);
  rtf_lens *L;
  ck_assert_int_eq(rtf_lens_load("/nonexistent/x.json", &L, &e), RTF_EIO);
}
END_TEST

START_TEST(sag_warnings) {
  /* A strongly curved surface 0.1 mm in front of the next vertex. */
  rtf_surface s[3] = {
      {.radius = 0, .thickness = 1, .ior = 0, .semi_aperture = 2},
      {.radius = 10, .thickness = 0.1, .ior = 1.5, .semi_aperture = 5},
      {.radius = -100, .thickness = 40, .ior = 1, .semi_aperture = 5},
  };
  rtf_lens *L;
  ck_assert_int_eq(rtf_lens_new(s, 3, "w", &L, NULL), RTF_OK);
  char w[4][RTF_ERROR_MSG_MAX];
  ck_assert_uint_eq(rtf_lens_warnings(L, w, 4), 1);
  ck_assert_ptr_nonnull(strstr(w[0], "surfaces 1 and 2 cross"));
  /* The deepest overlap is at the common semi-aperture 5: surface 1's sag
   * 10 - sqrt(75) = 1.3397 behind its vertex, surface 2's -(100 - sqrt(9975))
   * = -0.12508 behind its own, 0.1 mm further: 1.3397 - 0.1 + 0.12508. */
  ck_assert_msg(strstr(w[0], "at height 5 mm") && strstr(w[0], "1.365 mm behind"), "%s", w[0]);
  rtf_lens_free(L);

  /* A meniscus: surface 1's edge lies 1.34 mm behind its vertex, far past
   * the next vertex plane 0.5 mm away, but surface 2 (radius 9) curves the
   * same way and more: its edge is 0.5 + 9 - sqrt(56) = 2.017 mm behind
   * surface 1's vertex, so the glass is 0.68 mm thick there. No warning. */
  s[1].thickness = 0.5;
  s[2].radius = 9;
  ck_assert_int_eq(rtf_lens_new(s, 3, "meniscus", &L, NULL), RTF_OK);
  ck_assert_uint_eq(rtf_lens_warnings(L, w, 4), 0);
  rtf_lens_free(L);

  /* A surface right behind the stop (0 mm) whose edge curves toward the
   * scene (radius -20): inside the stop's opening (2 mm) it passes through
   * the hole; from 2 to 5 mm it lies in front of the stop's plane, through
   * the diaphragm: 20 - sqrt(375) = 0.635 mm at 5 mm. With the glass no wider
   * than the opening, nothing crosses. */
  rtf_surface t[3] = {
      {.radius = 0, .thickness = 0, .ior = 0, .semi_aperture = 2},
      {.radius = -20, .thickness = 3, .ior = 1.5, .semi_aperture = 5},
      {.radius = 1e6, .thickness = 40, .ior = 1, .semi_aperture = 5},
  };
  ck_assert_int_eq(rtf_lens_new(t, 3, "stop", &L, NULL), RTF_OK);
  ck_assert_uint_eq(rtf_lens_warnings(L, w, 4), 1);
  ck_assert_msg(strstr(w[0], "surfaces 0 and 1 cross") && strstr(w[0], "0.6351 mm") &&
                    strstr(w[0], "stop"), "%s", w[0]);
  rtf_lens_free(L);
  t[1].semi_aperture = t[2].semi_aperture = 2;
  ck_assert_int_eq(rtf_lens_new(t, 3, "stop", &L, NULL), RTF_OK);
  ck_assert_uint_eq(rtf_lens_warnings(L, w, 4), 0);
  rtf_lens_free(L);

  /* The six shipped lenses are real designs (Zemax sample library): none
   * has crossing surfaces, though several have meniscus edges past the
   * next vertex plane (dgauss28deg's surface 1: 2.6 mm against 0.5). */
  const char *names[] = {"dgauss28deg", "inversetelephoto", "petzval", "cooke40deg", "tessar",
                         "wideangle200deg"};
  for (size_t i = 0; i < 6; i++) {
    rtf_error e;
    ck_assert_msg(rtf_lens_load(names[i], &L, &e) == RTF_OK, "%s", e.msg);
    size_t nw = rtf_lens_warnings(L, w, 4);
    ck_assert_msg(nw == 0, "%s: %s", names[i], w[0]);
    rtf_lens_free(L);
  }
}
END_TEST

START_TEST(unknown_keys_warn_with_the_nearest) {
  /* Typos in optional keys would otherwise be ignored: abbe_number (for
   * abbe) leaves the glass without dispersion and says nothing. Each unknown
   * key is named with where it is and the nearest known key; known keys and
   * the source files' "metadata" give no warning. */
  const char *text =
      "{\"name\": \"singlet\", \"metadata\": {\"focalLength\": 1}, \"descripton\": \"x\",\n"
      " \"surfaces\": [{\"radius\": 0, \"thickness\": 10, \"ior\": 1, \"semi_aperture\": 5},\n"
      "  {\"radius\": 50, \"thickness\": 5, \"ior\": 1.5, \"semi_aperture\": 8, \"abbe_number\": 60},\n"
      "  {\"radius\": -50, \"thickness\": 40, \"ior\": 1, \"semi_aperture\": 8, \"Thickness\": 3}]}";
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_parse_json(text, strlen(text), "s.json", &L, &e) == RTF_OK, "%s", e.msg);
  char w[8][RTF_ERROR_MSG_MAX];
  size_t n = rtf_lens_warnings(L, w, 8);
  ck_assert_uint_eq(n, 3);
  ck_assert_str_eq(w[0], "s.json: surfaces[1]: unknown key \"abbe_number\" ignored (nearest known key: \"abbe\")");
  ck_assert_str_eq(w[1], "s.json: surfaces[2]: unknown key \"Thickness\" ignored (nearest known key: \"thickness\")");
  ck_assert_str_eq(w[2], "s.json: unknown key \"descripton\" ignored (nearest known key: \"description\")");
  /* The key was ignored, not read: no dispersion. */
  ck_assert_double_eq(L->surf[1].abbe, 0);
  /* Room for one: one written, the count says so. */
  ck_assert_uint_eq(rtf_lens_warnings(L, w, 1), 1);
  rtf_lens_free(L);
}
END_TEST

START_TEST(names_kept_trimmed_and_escaped) {
  /* A name with blanks at its ends and control characters inside is kept:
   * trimmed, with escapes for the controls, so that it fits one line of a
   * data set and reaches the data set (it was dropped before, and models
   * were then named "raytransfer"). */
  const char *text =
      "{\"name\": \" \\tDouble\\tGauss\\u0001 \\r\\n\", \"surfaces\": ["
      "{\"radius\": 0, \"thickness\": 10, \"ior\": 1, \"semi_aperture\": 5},"
      "{\"radius\": 50, \"thickness\": 5, \"ior\": 1.5, \"semi_aperture\": 8},"
      "{\"radius\": -50, \"thickness\": 40, \"ior\": 1, \"semi_aperture\": 8}]}";
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_parse_json(text, strlen(text), "n.json", &L, &e) == RTF_OK, "%s", e.msg);
  ck_assert_str_eq(L->name, "Double\\tGauss\\x01");
  rtf_tracer *tr;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, NULL), RTF_OK);
  rtf_raydata_plan p;
  rtf_raydata_plan_default(&p);
  p.heights = 2;
  p.rings = 1;
  rtf_raydata *rd;
  ck_assert_msg(rtf_raydata_generate(tr, &p, &rd, &e) == RTF_OK, "%s", e.msg);
  ck_assert_ptr_nonnull(rd->name);
  ck_assert_str_eq(rd->name, L->name);
  rtf_raydata_free(rd);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  /* Only blanks: the lens is still named. */
  const char *blank = "{\"name\": \" \\t \", \"surfaces\": [{\"radius\": 0, \"thickness\": 10, \"ior\": 1, "
                      "\"semi_aperture\": 5}]}";
  ck_assert_msg(rtf_lens_parse_json(blank, strlen(blank), "b.json", &L, &e) == RTF_OK, "%s", e.msg);
  ck_assert_str_eq(L->name, "lens");
  rtf_lens_free(L);
}
END_TEST

START_TEST(asphere_sag_warnings_and_resolve) {
  /* A flat base shaped by its r^2 term alone: sag a1 h^2 = 0.01 * 25 = 0.25 mm
   * toward the sensor at h = 5, past the next vertex 0.2 mm behind. The
   * spherical formula would see a flat surface and say nothing. */
  rtf_surface s[3] = {
      {.radius = 0, .thickness = 1, .ior = 0, .semi_aperture = 2},
      {.radius = 1e6, .thickness = 0.2, .ior = 1.5, .semi_aperture = 5, .asph = {0.01}},
      {.radius = -100, .thickness = 40, .ior = 1, .semi_aperture = 5},
  };
  rtf_lens *L;
  ck_assert_int_eq(rtf_lens_new(s, 3, "w", &L, NULL), RTF_OK);
  ck_assert(rtf_surface_is_aspheric(&L->surf[1]) && !rtf_surface_is_aspheric(&L->surf[2]));
  /* Paraxial curvature: 0 + 2 a1. */
  ck_assert_double_eq(rtf_surface_paraxial_curvature(&L->surf[1]), 0.02);
  char w[4][RTF_ERROR_MSG_MAX];
  ck_assert_uint_ge(rtf_lens_warnings(L, w, 4), 1);
  /* Surface 1 at h = 5 sits 0.25 mm toward the sensor, surface 2 (R = -100)
   * 0.125 mm toward the scene from its vertex 0.2 mm behind: they cross by
   * 0.25 - 0.2 + 0.125 = 0.175 mm (to the 4 digits the message prints). */
  ck_assert_msg(strstr(w[0], "surfaces 1 and 2 cross") && strstr(w[0], "0.175"), "%s", w[0]);
  rtf_lens_free(L);
  /* The shipped aspheric lens resolves by its short name and is aspheric. */
  L = load("phone-asph-test");
  size_t n = 0;
  for (size_t i = 0; i < L->nsurf; i++) n += (size_t)rtf_surface_is_aspheric(&L->surf[i]);
  ck_assert_uint_eq(n, 6);
  rtf_lens_free(L);
}
END_TEST

START_TEST(fuzz_regressions) {
  /* Inputs the fuzzer once crashed on (tests/regress/lens-*): parsed from an
   * exact-size buffer with no NUL after it, they must give a status. */
  const char *files[] = {"tests/regress/lens-strspn-overflow.bin"};
  for (size_t k = 0; k < sizeof files / sizeof *files; k++) {
    char *data;
    size_t len;
    rtf_error e;
    ck_assert_int_eq(rtf_read_file(tcheck_srcpath(files[k]), &data, &len, &e), RTF_OK);
    ck_assert_uint_ge(len, 1);
    char *exact = malloc(len - 1 ? len - 1 : 1);
    memcpy(exact, data + 1, len - 1);
    rtf_lens *L = NULL;
    int st = (data[0] & 1) ? rtf_lens_parse_dat(exact, len - 1, "r.dat", &L, &e)
                           : rtf_lens_parse_json(exact, len - 1, "r.json", &L, &e);
    ck_assert(st == RTF_OK || (L == NULL && e.msg[0]));
    rtf_lens_free(L);
    free(exact);
    rtf_free(data);
  }
}
END_TEST

int main(void) {
  Suite *s = suite_create("lens");
  TCase *tc = tcase_create("lens");
  tcase_add_loop_test(tc, six_lenses_match_cross_check, 0, 6);
  tcase_add_test(tc, thick_singlet_lensmaker);
  tcase_add_test(tc, thin_lens_focus);
  tcase_add_test(tc, dgauss_film_distance_of_paper);
  tcase_add_test(tc, dat_equals_json);
  tcase_add_test(tc, abbe_dispersion);
  tcase_add_loop_test(tc, bad_input_messages, 0, (int)(sizeof bad / sizeof bad[0]));
  tcase_add_test(tc, resolve_names);
  tcase_add_test(tc, sag_warnings);
  tcase_add_test(tc, unknown_keys_warn_with_the_nearest);
  tcase_add_test(tc, names_kept_trimmed_and_escaped);
  tcase_add_test(tc, asphere_sag_warnings_and_resolve);
  tcase_add_test(tc, fuzz_regressions);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
