/* test_zmx.c: the Zemax .zmx reader. A .zmx written by hand for a shipped
 * spherical lens traces as its ISET JSON does; UTF-16 files read as their
 * UTF-8 text; EVENASPH, conics, model and catalogue glasses, the stop on a
 * curved surface; conversion to ISET JSON and back; every refusal names the
 * file, the line and the keyword. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "rtf.h"
#include "tcheck.h"

static rtf_lens *load(const char *name) {
  rtf_lens *L = NULL;
  rtf_error e;
  ck_assert_msg(rtf_lens_load(name, &L, &e) == RTF_OK, "%s: %s", name, e.msg);
  return L;
}

/* Worst position / direction difference of the exact trace of A and B over
 * random rays from the sensor side; statuses must agree ray by ray. */
static double trace_difference(const rtf_lens *A, const rtf_lens *B) {
  rtf_tracer *ta, *tb;
  ck_assert_int_eq(rtf_tracer_new(A, 550, NULL, &ta, NULL), RTF_OK);
  ck_assert_int_eq(rtf_tracer_new(B, 550, NULL, &tb, NULL), RTF_OK);
  rtf_rng g;
  rtf_rng_seed(&g, 3, 0);
  double worst = 0, R = A->surf[A->nsurf - 1].semi_aperture;
  int pass = 0;
  for (int i = 0; i < 20000; i++) {
    rtf_ray in = {{2 * R * (rtf_rng_uniform(&g) - 0.5), 2 * R * (rtf_rng_uniform(&g) - 0.5), -1},
                  {0.8 * (rtf_rng_uniform(&g) - 0.5), 0.8 * (rtf_rng_uniform(&g) - 0.5), 1}},
            oa, ob;
    double n = sqrt(in.d[0] * in.d[0] + in.d[1] * in.d[1] + 1);
    for (int k = 0; k < 3; k++) in.d[k] /= n;
    int sa, sb;
    ck_assert_int_eq(rtf_tracer_trace(ta, &in, &oa, &sa), rtf_tracer_trace(tb, &in, &ob, &sb));
    ck_assert_int_eq(sa, sb);
    if (sa >= 0) continue;
    pass++;
    for (int k = 0; k < 3; k++)
      worst = fmax(worst, fmax(fabs(oa.o[k] - ob.o[k]), fabs(oa.d[k] - ob.d[k])));
  }
  ck_assert_int_gt(pass, 1000);
  rtf_tracer_free(ta);
  rtf_tracer_free(tb);
  return worst;
}

/* One surface of a .zmx written by zmx_text: curvature, DISZ, model glass
 * index after it (0: air), semi-diameter, whether it is the stop. */
typedef struct {
  double curv, disz, nd, diam;
  int stop;
} zrow;

/* A sequential .zmx of the rows between an object at infinity and a flat
 * image (static buffer). */
static const char *zmx_text(const zrow *r, int n) {
  static char buf[8192];
  size_t k = (size_t)snprintf(buf, sizeof buf, "VERS 1\nMODE SEQ\nUNIT MM\nSURF 0\n  DISZ INFINITY\n");
  for (int i = 0; i < n; i++) {
    k += (size_t)snprintf(buf + k, sizeof buf - k, "SURF %d\n%s  CURV %.17g\n  DISZ %.17g\n  DIAM %.17g\n",
                          i + 1, r[i].stop ? "  STOP\n" : "", r[i].curv, r[i].disz, r[i].diam);
    if (r[i].nd > 0)
      k += (size_t)snprintf(buf + k, sizeof buf - k, "  GLAS ___BLANK 1 0 %.17g 0\n", r[i].nd);
  }
  snprintf(buf + k, sizeof buf - k, "SURF %d\n  DISZ 0\n  DIAM 20\n", n + 1);
  return buf;
}

static rtf_lens *parse_rows(const zrow *r, int n) {
  const char *t = zmx_text(r, n);
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_parse_zmx(t, strlen(t), "rows.zmx", &L, &e) == RTF_OK, "%s", e.msg);
  return L;
}

/* The Cooke triplet of tests/data/zmx/cooke40deg.zmx (lenses/cooke40deg.json),
 * non-dispersive model glasses. */
static const zrow cooke_rows[] = {
    {4.54256382302171344E-02, 3.259, 1.6281393, 9.5, 0}, {-2.29484119698916819E-03, 6.008, 0, 9.5, 0},
    {-4.50186827533426356E-02, 1, 1.6330992, 5, 0},     {4.92805046323674320E-02, 0, 0, 5, 0},
    {0, 4.75, 0, 5, 1},                                 {1.25495708046784796E-02, 2.952, 1.6281393, 7.5, 0},
    {-5.43625985322098437E-02, 0, 0, 7.5, 0}};
enum { NCOOKE = sizeof cooke_rows / sizeof cooke_rows[0] };

/* Worst difference between the traces of A and B over random rays from the
 * sensor side, B's frame shifted by dz along the axis (B's sensor-side vertex
 * lies dz behind A's); statuses agree ray by ray (failing surfaces too,
 * after mapping B's by `map`, or any when map is NULL). *npass gets the rays
 * that passed. */
static double trace_difference_shifted(const rtf_lens *A, const rtf_lens *B, double dz,
                                       const int *map, int *npass) {
  rtf_tracer *ta, *tb;
  ck_assert_int_eq(rtf_tracer_new(A, 550, NULL, &ta, NULL), RTF_OK);
  rtf_output ob_out = {RTF_OUTPUT_PLANE, A->thickness + dz, 0};
  ck_assert_int_eq(rtf_tracer_new(B, 550, &ob_out, &tb, NULL), RTF_OK);
  rtf_rng g;
  rtf_rng_seed(&g, 5, 0);
  double worst = 0, R = A->surf[A->nsurf - 1].semi_aperture;
  int pass = 0;
  for (int i = 0; i < 20000; i++) {
    rtf_ray in = {{2 * R * (rtf_rng_uniform(&g) - 0.5), 2 * R * (rtf_rng_uniform(&g) - 0.5), -1},
                  {0.8 * (rtf_rng_uniform(&g) - 0.5), 0.8 * (rtf_rng_uniform(&g) - 0.5), 1}},
            ib, oa, ob;
    double n = sqrt(in.d[0] * in.d[0] + in.d[1] * in.d[1] + 1);
    for (int k = 0; k < 3; k++) in.d[k] /= n;
    ib = in;
    ib.o[2] += dz;
    int sa, sb, ra = rtf_tracer_trace(ta, &in, &oa, &sa), rb = rtf_tracer_trace(tb, &ib, &ob, &sb);
    ck_assert_int_eq(ra, rb);
    if (map && sa >= 0) ck_assert_int_eq(map[sa], sb);
    if (ra != RTF_RAY_PASS) continue;
    pass++;
    for (int k = 0; k < 3; k++)
      worst = fmax(worst, fmax(fabs(oa.o[k] - (ob.o[k] - (k == 2 ? dz : 0))), fabs(oa.d[k] - ob.d[k])));
  }
  *npass = pass;
  rtf_tracer_free(ta);
  rtf_tracer_free(tb);
  return worst;
}

START_TEST(negative_disz_is_sequential) {
  /* A negative DISZ puts a surface behind the previous one; a sequential
   * trace meets it all the same (ray parameter negative). Independent
   * reference: a virtual surface (flat, air on both sides, wide) changes no
   * ray, wherever it sits, so inserting one at a negative thickness must
   * leave every trace as it was, to rounding (1e-12 mm: the same surfaces,
   * one extra zero-power step). */
  rtf_lens *A = parse_rows(cooke_rows, NCOOKE);
  int map[NCOOKE], npass;
  /* (1) In the middle air gap: SURF 2's DISZ grows by 2.5, a virtual
   * surface there goes 2.5 back. */
  zrow r1[NCOOKE + 1];
  memcpy(r1, cooke_rows, 2 * sizeof *r1);
  r1[1].disz += 2.5;
  r1[2] = (zrow){0, -2.5, 0, 20, 0};
  memcpy(r1 + 3, cooke_rows + 2, (NCOOKE - 2) * sizeof *r1);
  rtf_lens *B = parse_rows(r1, NCOOKE + 1);
  /* The surface after the virtual one lies 2.5 mm in front of it. */
  ck_assert_double_eq(B->surf[2].thickness, -2.5);
  ck_assert_double_eq_tol(B->surf[3].z - B->surf[2].z, 2.5, 1e-12);
  for (int i = 0; i < NCOOKE; i++) map[i] = i < 2 ? i : i + 1;
  ck_assert_double_le(trace_difference_shifted(A, B, 0, map, &npass), 1e-12);
  ck_assert_int_gt(npass, 1000);
  /* A virtual surface is no material: it crosses nothing, although surface
   * 3's vertex lies in front of it. */
  char warn[8][RTF_ERROR_MSG_MAX];
  ck_assert_uint_eq(rtf_lens_warnings(A, warn, 8), 0);
  ck_assert_uint_eq(rtf_lens_warnings(B, warn, 8), 0);
  rtf_paraxial pa, pb;
  ck_assert_int_eq(rtf_lens_paraxial(A, 550, &pa, NULL), RTF_OK);
  ck_assert_int_eq(rtf_lens_paraxial(B, 550, &pb, NULL), RTF_OK);
  /* The same system: the ABCD products agree to rounding. */
  ck_assert_double_eq_tol(pb.efl_mm, pa.efl_mm, 1e-12 * pa.efl_mm);
  rtf_lens_free(B);
  /* (2) Behind the last vertex: the last DISZ 3, then a virtual surface and
   * DISZ -3 to the image (the file's image distance is negative, the image
   * plane in front of the sensor-side vertex). B's sensor-side vertex is the
   * virtual surface, 3 mm behind A's. */
  zrow r2[NCOOKE + 1];
  memcpy(r2, cooke_rows, NCOOKE * sizeof *r2);
  r2[NCOOKE - 1].disz = 3;
  r2[NCOOKE] = (zrow){0, -3, 0, 20, 0};
  B = parse_rows(r2, NCOOKE + 1);
  ck_assert_double_eq(B->image_distance, -3);
  for (int i = 0; i < NCOOKE; i++) map[i] = i;
  ck_assert_double_le(trace_difference_shifted(A, B, 3, map, &npass), 1e-12);
  ck_assert_int_gt(npass, 1000);
  ck_assert_int_eq(rtf_lens_paraxial(B, 550, &pb, NULL), RTF_OK);
  ck_assert_double_eq_tol(pb.efl_mm, pa.efl_mm, 1e-12 * pa.efl_mm);
  /* The focus stays where it was: 3 mm nearer B's sensor-side vertex. */
  ck_assert_double_eq_tol(pb.bfl_mm, pa.bfl_mm - 3, 1e-9);
  rtf_lens_free(B);
  rtf_lens_free(A);
}
END_TEST

START_TEST(stop_inside_first_element_sag) {
  /* The phone-lens pattern: the stop first, its DISZ negative, so that the
   * first lens vertex stands 0.5 mm in front of the stop plane. Sequentially
   * a ray from the scene is clipped where its straight line in front of the
   * lens crosses the stop plane: a ray parallel to the axis at height h
   * passes the stop exactly when h <= its semi-diameter (3 mm), and then
   * traces as through the same file with the stop opened wide. */
  zrow r[NCOOKE];
  r[0] = (zrow){0, -0.5, 0, 3, 1};
  memcpy(r + 1, cooke_rows, 4 * sizeof *r);
  memcpy(r + 5, cooke_rows + 5, 2 * sizeof *r);
  r[4].disz = 4.75; /* the old stop's gap joins the gap it stood in */
  rtf_lens *L = parse_rows(r, NCOOKE);
  ck_assert_uint_eq(L->stop, 0);
  ck_assert_double_eq_tol(L->surf[1].z - L->surf[0].z, 0.5, 1e-12);
  r[0].diam = 100;
  rtf_lens *W = parse_rows(r, NCOOKE);
  rtf_tracer *tl, *tw;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tl, NULL), RTF_OK);
  ck_assert_int_eq(rtf_tracer_new(W, 550, NULL, &tw, NULL), RTF_OK);
  int clipped = 0, passed = 0;
  for (int k = 0; k <= 80; k++) {
    double h = 4.0 * k / 80 + 1e-3; /* never exactly on the rim */
    rtf_ray in = {{0, h, L->thickness + 5}, {0, 0, -1}}, ol, ow;
    int sl, sw;
    int stl = rtf_tracer_trace_back(tl, &in, -1, &ol, &sl);
    int stw = rtf_tracer_trace_back(tw, &in, -1, &ow, &sw);
    if (h > 3) {
      ck_assert_int_eq(stl, RTF_RAY_CLIPPED);
      ck_assert_int_eq(sl, 0);
      clipped++;
      continue;
    }
    ck_assert_int_eq(stl, stw);
    ck_assert_int_eq(sl, sw);
    if (stl != RTF_RAY_PASS) continue;
    passed++;
    for (int j = 0; j < 3; j++) ck_assert_double_eq(ol.o[j], ow.o[j]); /* the same arithmetic */
  }
  ck_assert_int_gt(clipped, 10);
  ck_assert_int_gt(passed, 30);
  rtf_tracer_free(tl);
  rtf_tracer_free(tw);
  rtf_lens_free(L);
  rtf_lens_free(W);
}
END_TEST

START_TEST(optimisation_flags_are_skipped) {
  /* Variable flags on thickness and conic (VDSZ, VCON, as optimised files
   * carry them, like VCUR and VPAR) change no surface: the lens reads bit for
   * bit as without them. */
  const char *t = zmx_text(cooke_rows, NCOOKE);
  static char flagged[16384];
  size_t k = 0;
  for (const char *p = t; *p; p++) {
    flagged[k++] = *p;
    if (*p == '\n' && !strncmp(p + 1, "  DISZ", 6)) {
      const char *eol = strchr(p + 1, '\n');
      memcpy(flagged + k, p + 1, (size_t)(eol - p));
      k += (size_t)(eol - p);
      p = eol;
      k += (size_t)sprintf(flagged + k, "  VDSZ 0 0\n  VCON 0 0\n");
    }
  }
  flagged[k] = 0;
  ck_assert_ptr_nonnull(strstr(flagged, "VDSZ"));
  rtf_lens *A, *B;
  rtf_error e;
  ck_assert_msg(rtf_lens_parse_zmx(t, strlen(t), "a.zmx", &A, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_lens_parse_zmx(flagged, k, "b.zmx", &B, &e) == RTF_OK, "%s", e.msg);
  ck_assert_uint_eq(A->nsurf, B->nsurf);
  ck_assert(memcmp(A->surf, B->surf, A->nsurf * sizeof *A->surf) == 0);
  rtf_lens_free(A);
  rtf_lens_free(B);
}
END_TEST

START_TEST(hand_written_cooke_traces_as_json) {
  rtf_lens *Z = load(tcheck_srcpath("tests/data/zmx/cooke40deg.zmx"));
  rtf_lens *J = load("cooke40deg");
  ck_assert_uint_eq(Z->nsurf, J->nsurf);
  ck_assert_uint_eq(Z->stop, J->stop);
  ck_assert_double_eq(Z->image_distance, J->image_distance);
  /* The .zmx gives curvatures to 18 digits: radii agree to rounding. */
  for (size_t i = 0; i < J->nsurf; i++)
    ck_assert_double_le(fabs(Z->surf[i].radius - J->surf[i].radius), 1e-13 * fabs(J->surf[i].radius));
  /* 1e-9 mm: the bound; radii differing in the last bit move rays
   * by ~1e-14 mm. */
  ck_assert_double_le(trace_difference(Z, J), 1e-9);
  rtf_paraxial pz, pj;
  ck_assert_int_eq(rtf_lens_paraxial(Z, 550, &pz, NULL), RTF_OK);
  ck_assert_int_eq(rtf_lens_paraxial(J, 550, &pj, NULL), RTF_OK);
  ck_assert_double_eq_tol(pz.efl_mm, pj.efl_mm, 1e-12 * pj.efl_mm);
  rtf_lens_free(Z);
  rtf_lens_free(J);
}
END_TEST

/* The UTF-8 text as UTF-16 with a byte-order mark (big or little endian). */
static char *to_utf16(const char *t, size_t n, int big, size_t *len) {
  char *b = malloc(2 * n + 2);
  b[0] = big ? (char)0xFE : (char)0xFF;
  b[1] = big ? (char)0xFF : (char)0xFE;
  for (size_t i = 0; i < n; i++) { /* the file is ASCII */
    b[2 + 2 * i + (big ? 1 : 0)] = t[i];
    b[2 + 2 * i + (big ? 0 : 1)] = 0;
  }
  *len = 2 * n + 2;
  return b;
}

START_TEST(utf16_reads_as_utf8) {
  char *text;
  size_t n;
  ck_assert_int_eq(rtf_read_file(tcheck_srcpath("tests/data/zmx/cooke40deg.zmx"), &text, &n, NULL),
                   RTF_OK);
  rtf_lens *A, *B;
  rtf_error e;
  ck_assert_int_eq(rtf_lens_parse_zmx(text, n, "a.zmx", &A, &e), RTF_OK);
  for (int big = 0; big < 2; big++) {
    size_t m;
    char *u = to_utf16(text, n, big, &m);
    ck_assert(rtf_zmx_sniff(u, m));
    ck_assert_msg(rtf_lens_parse_zmx(u, m, "b.zmx", &B, &e) == RTF_OK, "%s", e.msg);
    ck_assert_str_eq(A->name, B->name);
    ck_assert_uint_eq(A->nsurf, B->nsurf);
    ck_assert(memcmp(A->surf, B->surf, A->nsurf * sizeof *A->surf) == 0);
    rtf_lens_free(B);
    /* A truncated UTF-16 file (odd byte count) is refused. */
    ck_assert_int_eq(rtf_lens_parse_zmx(u, m - 1, "b.zmx", &B, &e), RTF_EPARSE);
    ck_assert_str_eq(e.msg, "b.zmx: UTF-16 text with an odd number of bytes (truncated?)");
    free(u);
  }
  /* Not Zemax: JSON and .dat text is not taken for a .zmx. */
  ck_assert(!rtf_zmx_sniff("{\"surfaces\": []}", 16));
  ck_assert(!rtf_zmx_sniff("# pbrt\n 10 1 1.5 4\n", 19));
  rtf_lens_free(A);
  rtf_free(text);
}
END_TEST

/* A small aspheric file: EVENASPH with a conic and terms, a stop on a curved
 * aspheric surface, a catalogue glass and a model glass, a curvature so small
 * the lens model counts the surface flat. */
static const char *asph_zmx =
    "\xEF\xBB\xBFVERS 190513 80 123457 L123457\n"
    "MODE SEQ\n"
    "NAME \"test asphere\"\n"
    "UNIT MM X W X CM MR CPMM\n"
    "ENPD 2\n"
    "SURF 0\n  TYPE STANDARD\n  CURV 0.0\n  DISZ INFINITY\n"
    "SURF 1\n  STOP\n  TYPE EVENASPH\n  CURV 0.4\n  CONI -1.5\n  PARM 1 0.0\n  PARM 2 0.01\n"
    "  PARM 3 -2D-3\n  DISZ 1.0\n  GLAS E48R 0 0 1.53 56 0 0 0 0 0 0\n  DIAM 1.0 1 0 0 1 \"\"\n"
    "SURF 2\n  TYPE EVENASPH\n  CURV -0.1\n  PARM 1 0.003\n  DISZ 0.5\n  DIAM 1.2 1 0 0 1 \"\"\n"
    "SURF 3\n  TYPE STANDARD\n  CURV 2e-7\n  DISZ 0.3\n  GLAS ___BLANK 1 0 1.5168 64.17 0 0 0\n"
    "  DIAM 1.5\n"
    "SURF 4\n  TYPE STANDARD\n  CURV 0\n  DISZ 0.2\n  DIAM 1.5\n  GLAS S-LAH99 0 0 1.9 31.1 0 0\n"
    "SURF 5\n  TYPE STANDARD\n  CURV 0\n  DISZ 2.0\n  DIAM 1.5\n"
    "SURF 6\n  TYPE STANDARD\n  CURV 0\n  DISZ 0\n  DIAM 1.5\n"
    "OPER EFFL 0 0 0 0 0 0 4 1\n";

/* ODDASPH: PARM n is beta_n, the coefficient of r^n. A two-element file
 * (stop in front) reads into the lens model's odd terms with the numbers
 * the file gives, converts to ISET JSON with "odd_aspheric" and traces
 * bit for bit as that JSON read back. */
static const char *odd_zmx =
    "VERS 190513 80 123457 L123457\n"
    "MODE SEQ\nNAME \"odd test\"\nUNIT MM X W X CM MR CPMM\n"
    "SURF 0\n  TYPE STANDARD\n  CURV 0.0\n  DISZ INFINITY\n"
    "SURF 1\n  STOP\n  TYPE STANDARD\n  CURV 0\n  DISZ 0\n  DIAM 0.8\n"
    "SURF 2\n  TYPE ODDASPH\n  CURV 0.5\n  CONI 1.15\n  PARM 1 0\n  PARM 2 0\n"
    "  PARM 3 -1.895E-2\n  PARM 4 2.426E-2\n  PARM 5 -5.123E-2\n  PARM 6 8.371E-4\n"
    "  PARM 7 7.85E-3\n  PARM 8 4.091E-3\n  DISZ 1.2\n  GLAS ___BLANK 1 0 1.471 76.6 0 0 0\n"
    "  DIAM 1.0\n"
    "SURF 3\n  TYPE ODDASPH\n  CURV 0.03\n  PARM 2 1e-3\n  PARM 3 -4.966E-3\n  DISZ 0.9\n"
    "  DIAM 1.1\n"
    "SURF 4\n  TYPE ODDASPH\n  CURV -0.45\n  CONI 1.1\n  PARM 3 -4.388E-2\n  PARM 4 -2.555E-2\n"
    "  DISZ 0.75\n  GLAS ___BLANK 1 0 1.603 27.5 0 0 0\n  DIAM 1.15\n"
    "SURF 5\n  TYPE STANDARD\n  CURV -0.157\n  DISZ 2.0\n  DIAM 1.5\n"
    "SURF 6\n  TYPE STANDARD\n  CURV 0\n  DISZ 0\n  DIAM 3\n";

START_TEST(oddasph_converts_and_traces_as_json) {
  rtf_lens *Z, *J;
  rtf_error e;
  ck_assert_msg(rtf_lens_parse_zmx(odd_zmx, strlen(odd_zmx), "odd.zmx", &Z, &e) == RTF_OK, "%s",
                e.msg);
  ck_assert_uint_eq(Z->nsurf, 5);
  const rtf_surface *s = &Z->surf[1];
  ck_assert(s->radius == 1 / 0.5 && s->conic == 1.15);
  ck_assert(s->odd[0] == 0 && s->odd[1] == 0 && s->odd[2] == -1.895e-2 && s->odd[7] == 4.091e-3);
  for (int i = 0; i < RTF_ASPHERE_MAX_TERMS; i++) ck_assert(s->asph[i] == 0);
  ck_assert(Z->surf[2].odd[1] == 1e-3 && Z->surf[2].odd[2] == -4.966e-3);
  ck_assert(Z->surf[3].odd[3] == -2.555e-2);
  /* The r^2 term joins the paraxial curvature: c + 2 beta_2 (exact sums). */
  ck_assert_double_le(fabs(rtf_surface_paraxial_curvature(&Z->surf[2]) - (0.03 + 2e-3)), 1e-15);
  char path[] = "/tmp/rtf-oddzmx-XXXXXX";
  int fd = mkstemp(path);
  ck_assert_int_ge(fd, 0);
  close(fd);
  ck_assert_msg(rtf_lens_write_json(Z, path, &e) == RTF_OK, "%s", e.msg);
  char *text;
  size_t n;
  ck_assert_int_eq(rtf_read_file(path, &text, &n, NULL), RTF_OK);
  ck_assert(strstr(text, "\"odd_aspheric\": [0, 0, -0.01895, 0.02426") != NULL);
  rtf_free(text);
  J = load(path);
  remove(path);
  for (size_t i = 0; i < Z->nsurf; i++)
    ck_assert(memcmp(Z->surf[i].odd, J->surf[i].odd, sizeof Z->surf[i].odd) == 0);
  /* Bit for bit: the JSON holds the same numbers (17 digits). */
  ck_assert(trace_difference(Z, J) == 0);
  rtf_lens_free(Z);
  rtf_lens_free(J);
}
END_TEST

START_TEST(evenasph_glasses_and_stop) {
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_parse_zmx(asph_zmx, strlen(asph_zmx), "t.zmx", &L, &e) == RTF_OK, "%s",
                e.msg);
  ck_assert_str_eq(L->name, "test asphere");
  /* The stop on the curved SURF 1 is a flat stop row at its vertex. */
  ck_assert_uint_eq(L->nsurf, 6);
  ck_assert_uint_eq(L->stop, 0);
  ck_assert_double_eq(L->surf[0].radius, 0);
  ck_assert_double_eq(L->surf[0].thickness, 0);
  ck_assert_double_eq(L->surf[0].semi_aperture, 1.0);
  const rtf_surface *s = &L->surf[1];
  ck_assert_double_eq_tol(s->radius, 2.5, 1e-15);
  ck_assert_double_eq(s->conic, -1.5);
  ck_assert_double_eq(s->asph[0], 0);
  ck_assert_double_eq(s->asph[1], 0.01);
  ck_assert_double_eq(s->asph[2], -0.002); /* written 2D-3, Fortran style */
  /* E48R from the table (its nd, Vd; not the file's numbers): the lens model
   * gives nd at the d line and (nd - 1) / Vd between F and C. 1e-12: the
   * Cauchy fit's rounding. */
  const rtf_glass *g = rtf_glass_find("e48r");
  ck_assert_ptr_nonnull(g);
  ck_assert_double_eq_tol(rtf_lens_ior(L, 1, 587.56), g->nd, 1e-12);
  ck_assert_double_eq_tol(rtf_lens_ior(L, 1, 486.1) - rtf_lens_ior(L, 1, 656.3),
                          (g->nd - 1) / g->vd, 1e-12);
  ck_assert_double_eq(L->surf[2].asph[0], 0.003);
  ck_assert_double_eq_tol(L->surf[2].radius, -10, 1e-14);
  /* CURV 2e-7 (R = 5e6 mm, flat to the lens model) keeps its sag as an r^2
   * term c / 2. */
  ck_assert_double_eq(L->surf[3].radius, 1e6);
  ck_assert_double_eq(L->surf[3].asph[0], 1e-7);
  ck_assert_double_eq_tol(rtf_lens_ior(L, 3, 587.56), 1.5168, 1e-12);
  ck_assert_double_eq(L->image_distance, 2.0);
  /* SURF 4's S-LAH99 is not in the table: the nd and Vd the file gives for it. */
  ck_assert_double_eq_tol(rtf_lens_ior(L, 4, 587.56), 1.9, 1e-12);
  ck_assert_double_eq_tol(rtf_lens_ior(L, 4, 486.1) - rtf_lens_ior(L, 4, 656.3), 0.9 / 31.1,
                          1e-12);
  /* Paraxial: c + 2 a1 on every surface, thin-lens chain checked by the ABCD
   * in test_asphere; here the EFL is finite and positive. */
  rtf_paraxial p;
  ck_assert_int_eq(rtf_lens_paraxial(L, 550, &p, &e), RTF_OK);
  ck_assert(p.efl_mm > 0 && isfinite(p.efl_mm));
  /* Converted to ISET JSON and read back: the same lens, bit for bit. */
  char path[] = "/tmp/rtf-zmx-XXXXXX";
  int fd = mkstemp(path);
  ck_assert_int_ge(fd, 0);
  close(fd);
  ck_assert_msg(rtf_lens_write_json(L, path, &e) == RTF_OK, "%s", e.msg);
  rtf_lens *M = load(path);
  ck_assert_uint_eq(M->nsurf, L->nsurf);
  for (size_t i = 0; i < L->nsurf; i++) {
    ck_assert(M->surf[i].radius == L->surf[i].radius);
    ck_assert(M->surf[i].ior == L->surf[i].ior);
    ck_assert(M->surf[i].abbe == L->surf[i].abbe);
    ck_assert(M->surf[i].conic == L->surf[i].conic);
    ck_assert(memcmp(M->surf[i].asph, L->surf[i].asph, sizeof s->asph) == 0);
  }
  ck_assert_double_eq(trace_difference(L, M), 0);
  remove(path);
  rtf_lens_free(M);
  rtf_lens_free(L);
}
END_TEST

/* Refusals: each message names the file, the line and what is wrong. */
static const struct {
  const char *text, *msg;
} refused[] = {
    {"MODE NSC\nSURF 0\n", "r.zmx:1: MODE NSC: only sequential (MODE SEQ) files"},
    {"MODE SEQ\nUNIT IN X W\n", "r.zmx:2: UNIT IN: lens units must be mm (UNIT MM)"},
    {"MODE SEQ\nSURF 0\n  TYPE TOROIDAL\n",
     "r.zmx:3: TYPE TOROIDAL: surface type not supported (STANDARD, EVENASPH and ODDASPH "
     "are)"},
    {"MODE SEQ\nSURF 0\n  TYPE ODDASPH\n  PARM 1 1e-3\n",
     "r.zmx:4: PARM 1 0.001: the ODDASPH r^1 term makes the vertex a cone, which is not "
     "supported"},
    {"MODE SEQ\nSURF 0\n  TYPE ODDASPH\n  PARM 9 1e-3\n",
     "r.zmx:4: PARM 9: ODDASPH takes parameters 1..8 (r^1 .. r^8)"},
    {"MODE SEQ\nSURF 0\n  DECX 1\n", "r.zmx:3: keyword 'DECX' is not supported on a surface"},
    {"MODE SEQ\nWAVE 1\n", "r.zmx:2: keyword 'WAVE' is not supported"},
    {"MODE SEQ\nSURF 0\nSURF 2\n", "r.zmx:3: SURF 2 out of order (expected SURF 1)"},
    {"MODE SEQ\nSURF 0\n  CURV abc\n", "r.zmx:3: CURV: 'abc' is not a number"},
    {"MODE SEQ\nSURF 0\n  DIAM\n", "r.zmx:3: DIAM: a number is missing"},
    {"MODE SEQ\nSURF 0\n  DIAM nan\n", "r.zmx:3: DIAM: nan is not a finite number"},
    {"MODE SEQ\nSURF 0\n  GLAS UNOBTAINIUM 0 0\n",
     "r.zmx:3: GLAS: glass 'UNOBTAINIUM' is neither in the built-in table (lenses/README.md) nor "
     "given with its nd and Vd"},
    {"MODE SEQ\nSURF 0\n  GLAS UNOBTAINIUM 0 0 0 0 0 0\n",
     "r.zmx:3: GLAS: glass 'UNOBTAINIUM' is neither in the built-in table (lenses/README.md) nor "
     "given with its nd and Vd"},
    {"MODE SEQ\nSURF 0\n  GLAS MIRROR 0 0\n", "r.zmx:3: GLAS MIRROR: mirrors are not supported"},
    {"MODE SEQ\nSURF 0\n  GLAS ___BLANK 1 0 0.5 50\n",
     "r.zmx:3: GLAS ___BLANK: nd 0.5 is not an optical index"},
    {"MODE SEQ\nSURF 0\n  PARM 2 0.1\n",
     "r.zmx:3: PARM 2 0.1 on a STANDARD surface (which has no parameters)"},
    {"MODE SEQ\nSURF 0\n  TYPE EVENASPH\n  PARM 9 0.1\n",
     "r.zmx:4: PARM 9: EVENASPH takes parameters 1..8 (r^2 .. r^16)"},
    {"MODE SEQ\nSURF 0\n  CLAP 0.5 2\n",
     "r.zmx:3: CLAP 0.5 2: only a full circular aperture (CLAP 0 R) is supported"},
    {"MODE SEQ\nSURF 0\n  DISZ INFINITY\nSURF 1\n  DISZ 1\n  DIAM 1\nSURF 2\n",
     "r.zmx: 0 surfaces marked STOP; exactly one is needed"},
    {"MODE SEQ\nSURF 0\nSURF 1\n  STOP\n  DISZ INFINITY\n  DIAM 1\nSURF 2\n",
     "r.zmx:5: DISZ INFINITY is allowed on the object only"},
    {"MODE SEQ\nSURF 0\nSURF 1\n  STOP\n  DISZ 1\nSURF 2\n",
     "r.zmx:3: surface 1 has no DIAM (semi-diameter)"},
    {"MODE SEQ\nSURF 0\nSURF 1\n  STOP\n  DISZ 1\n  DIAM 1\nSURF 2\n  CURV 0.1\n",
     "r.zmx:7: curved image surface (CURV 0.1) is not supported"},
    {"MODE SEQ\nSURF 0\nSURF 1\n", "r.zmx: 2 SURF records; a lens needs the object, a surface and the image"},
    {"VERS 1\n", "r.zmx: no SURF records: not a Zemax lens file"},
    {"SURF 0\nSURF 1\nSURF 2\n", "r.zmx: no MODE line (a sequential file has MODE SEQ)"},
    {"MODE SEQ\nSURF 0\n  CURV 1\x01\n", "r.zmx:3: control byte 0x01: not a text file"},
    /* A stop row and a conic on the same lens model surface is fine; a
     * semi-diameter beyond a prolate conic's rim is not. */
    /* A keyword without its value (found by fuzz_zmx: the message read an
     * unset buffer). */
    {"MODE SEQ\nUNIT\n", "r.zmx:2: UNIT : lens units must be mm (UNIT MM)"},
    {"MODE\n", "r.zmx:1: MODE : only sequential (MODE SEQ) files"},
    {"MODE SEQ\nSURF 0\n  TYPE\n", "r.zmx:3: TYPE : surface type not supported (STANDARD, EVENASPH and ODDASPH are)"},
    /* Negative thicknesses are traced; one the model cannot hold is the
     * scene-side vertex behind the sensor-side one. */
    {"MODE SEQ\nSURF 0\nSURF 1\n  STOP\n  DISZ -3\n  DIAM 1\nSURF 2\n  CURV 0.1\n  DISZ 1\n"
     "  DIAM 1\n  GLAS N-BK7\nSURF 3\n  DISZ 5\n  DIAM 1\nSURF 4\n",
     "r.zmx:3: surface 0: thickness -3 puts the scene-side vertex 2 mm behind the sensor-side one "
     "(the thicknesses up to the last surface must not sum to less than 0)"},
    {"MODE SEQ\nSURF 0\nSURF 1\n  STOP\n  DISZ 1\n  DIAM 0.5\nSURF 2\n  CURV 1\n  CONI 1\n"
     "  DISZ 1\n  DIAM 0.9\n  GLAS N-BK7\nSURF 3\n  DISZ 1\n  DIAM 1\nSURF 4\n",
     "r.zmx:7: surface 1: semi_aperture 0.9 exceeds the conic's aperture 0.707107 (radius 1, conic "
     "1)"},
};

START_TEST(refusals_name_file_line_keyword) {
  rtf_lens *L = (rtf_lens *)1;
  rtf_error e;
  int st = rtf_lens_parse_zmx(refused[_i].text, strlen(refused[_i].text), "r.zmx", &L, &e);
  ck_assert_int_ne(st, RTF_OK);
  ck_assert_ptr_null(L);
  ck_assert_str_eq(e.msg, refused[_i].msg);
  /* NULL error: the same status, nothing written. */
  ck_assert_int_eq(rtf_lens_parse_zmx(refused[_i].text, strlen(refused[_i].text), "r.zmx", &L, NULL),
                   st);
}
END_TEST

START_TEST(allocation_failures_leave_nothing) {
  /* Make allocation k fail for every k until the parse succeeds: each
   * failure is RTF_ENOMEM with no lens (leaks are caught under valgrind). */
  for (long k = 0;; k++) {
    rtf_alloc_fail_after(k);
    rtf_lens *L;
    rtf_error e;
    int st = rtf_lens_parse_zmx(asph_zmx, strlen(asph_zmx), "t.zmx", &L, &e);
    rtf_alloc_fail_after(-1);
    if (st == RTF_OK) {
      rtf_lens_free(L);
      break;
    }
    ck_assert_int_eq(st, RTF_ENOMEM);
    ck_assert_ptr_null(L);
    ck_assert(k < 100);
  }
}
END_TEST

int main(void) {
  Suite *s = suite_create("zmx");
  TCase *tc = tcase_create("zmx");
  tcase_add_test(tc, hand_written_cooke_traces_as_json);
  tcase_add_test(tc, utf16_reads_as_utf8);
  tcase_add_test(tc, evenasph_glasses_and_stop);
  tcase_add_test(tc, oddasph_converts_and_traces_as_json);
  tcase_add_test(tc, negative_disz_is_sequential);
  tcase_add_test(tc, stop_inside_first_element_sag);
  tcase_add_test(tc, optimisation_flags_are_skipped);
  tcase_add_loop_test(tc, refusals_name_file_line_keyword, 0,
                      (int)(sizeof refused / sizeof refused[0]));
  tcase_add_test(tc, allocation_failures_leave_nothing);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
