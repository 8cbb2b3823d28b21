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
     "r.zmx:3: TYPE TOROIDAL: surface type not supported (STANDARD and EVENASPH are)"},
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
  tcase_add_loop_test(tc, refusals_name_file_line_keyword, 0,
                      (int)(sizeof refused / sizeof refused[0]));
  tcase_add_test(tc, allocation_failures_leave_nothing);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
