/* test_image.c: PFM round trips (bit exact), PNG encoding and write errors. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "image.h"
#include "rtf.h"
#include "tcheck.h"

static char dir[64];

static void setup(void) {
  snprintf(dir, sizeof dir, "/tmp/rtf-image-XXXXXX");
  ck_assert_ptr_nonnull(mkdtemp(dir));
}

static void teardown(void) {
  char cmd[128];
  snprintf(cmd, sizeof cmd, "rm -rf %s", dir);
  ck_assert_int_eq(system(cmd), 0);
}

START_TEST(pfm_round_trip_is_exact) {
  rtf_image *a, *b;
  rtf_error e;
  ck_assert_int_eq(rtf_image_new(7, 5, &a, &e), RTF_OK);
  for (size_t i = 0; i < 3 * 7 * 5; i++) a->px[i] = (float)(i * 0.37 - 3.0) / 7.0f;
  char path[128];
  snprintf(path, sizeof path, "%s/a.pfm", dir);
  ck_assert_int_eq(rtf_image_write_pfm(a, path, &e), RTF_OK);
  ck_assert_int_eq(rtf_image_read_pfm(path, &b, &e), RTF_OK);
  ck_assert_uint_eq(b->width, 7);
  ck_assert_uint_eq(b->height, 5);
  /* the first row of the image is the last row of the file */
  ck_assert(memcmp(a->px, b->px, 3 * 7 * 5 * sizeof(float)) == 0);
  rtf_image_free(a);
  rtf_image_free(b);
}
END_TEST

START_TEST(pfm_grey_big_endian_is_read) {
  /* A 2x1 grey big-endian PFM (positive scale): values 1 and -2. */
  char path[128];
  snprintf(path, sizeof path, "%s/g.pfm", dir);
  FILE *f = fopen(path, "wb");
  fputs("Pf\n2 1\n1.0\n", f);
  const unsigned char v[8] = {0x3f, 0x80, 0, 0, 0xc0, 0, 0, 0};
  fwrite(v, 1, 8, f);
  fclose(f);
  rtf_image *b;
  rtf_error e;
  ck_assert_int_eq(rtf_image_read_pfm(path, &b, &e), RTF_OK);
  ck_assert_float_eq(b->px[0], 1.0f);
  ck_assert_float_eq(b->px[2], 1.0f);
  ck_assert_float_eq(b->px[3], -2.0f);
  rtf_image_free(b);
}
END_TEST

START_TEST(pfm_errors_name_the_file) {
  char path[128];
  snprintf(path, sizeof path, "%s/bad.pfm", dir);
  FILE *f = fopen(path, "wb");
  fputs("PF\n4 4\n-1.0\nshort", f);
  fclose(f);
  rtf_image *b;
  rtf_error e;
  ck_assert_int_eq(rtf_image_read_pfm(path, &b, &e), RTF_EPARSE);
  ck_assert_ptr_nonnull(strstr(e.msg, "bad.pfm"));
  ck_assert_ptr_null(b);
  f = fopen(path, "wb");
  fputs("P6\n4 4\n255\n", f);
  fclose(f);
  ck_assert_int_eq(rtf_image_read_pfm(path, &b, &e), RTF_EPARSE);
  ck_assert_ptr_nonnull(strstr(e.msg, "not a PFM"));
}
END_TEST

START_TEST(png_written_and_errors_reported) {
  rtf_image *a;
  rtf_error e;
  ck_assert_int_eq(rtf_image_new(16, 8, &a, &e), RTF_OK);
  for (size_t i = 0; i < 3 * 16 * 8; i++) a->px[i] = (float)i / (3 * 16 * 8);
  char path[128];
  snprintf(path, sizeof path, "%s/a.png", dir);
  ck_assert_int_eq(rtf_image_write_png(a, path, 1.0, &e), RTF_OK);
  FILE *f = fopen(path, "rb");
  unsigned char sig[8];
  ck_assert_uint_eq(fread(sig, 1, 8, f), 8);
  fclose(f);
  ck_assert(memcmp(sig, "\x89PNG\r\n\x1a\n", 8) == 0);
  snprintf(path, sizeof path, "%s/missing/a.png", dir);
  ck_assert_int_eq(rtf_image_write_png(a, path, 1.0, &e), RTF_EIO);
  ck_assert_ptr_nonnull(strstr(e.msg, "missing/a.png"));
  /* Allocation failures anywhere in the writer are reported, never crash. */
  snprintf(path, sizeof path, "%s/b.png", dir);
  for (long n = 0; n < 40; n++) {
    rtf_alloc_fail_after(n);
    int st = rtf_image_write_png(a, path, 1.0, &e);
    rtf_alloc_fail_after(-1);
    ck_assert(st == RTF_OK || st == RTF_ENOMEM || st == RTF_EIO);
  }
  rtf_image_free(a);
}
END_TEST

START_TEST(srgb_curve) {
  /* The sRGB standard's break point and end points. */
  ck_assert_double_eq_tol(rtf_image_srgb_encode(0.0031308), 12.92 * 0.0031308, 1e-12);
  ck_assert_double_eq_tol(rtf_image_srgb_encode(0.0031309), 0.0404512, 1e-6);
  ck_assert_double_eq(rtf_image_srgb_encode(1.5), 1.0);
  ck_assert_double_eq(rtf_image_srgb_encode(-1), 0.0);
  ck_assert_double_eq_tol(rtf_image_srgb_encode(0.5), 0.735357, 1e-5);
}
END_TEST

START_TEST(bad_sizes) {
  rtf_image *a;
  rtf_error e;
  ck_assert_int_eq(rtf_image_new(0, 5, &a, &e), RTF_EINVAL);
  ck_assert_int_eq(rtf_image_new((size_t)1 << 62, 5, &a, &e), RTF_EINVAL);
}
END_TEST

int main(void) {
  Suite *s = suite_create("image");
  TCase *tc = tcase_create("image");
  tcase_set_timeout(tc, 60); /* generous: machines running many builds at once */
  tcase_add_checked_fixture(tc, setup, teardown);
  tcase_add_test(tc, pfm_round_trip_is_exact);
  tcase_add_test(tc, pfm_grey_big_endian_is_read);
  tcase_add_test(tc, pfm_errors_name_the_file);
  tcase_add_test(tc, png_written_and_errors_reported);
  tcase_add_test(tc, srgb_curve);
  tcase_add_test(tc, bad_sizes);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
