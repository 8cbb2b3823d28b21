/* test_util.c: errors, atomic files, the random generator, allocation hook. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "rtf.h"
#include "tcheck.h"

START_TEST(error_messages) {
  rtf_error e;
  ck_assert_int_eq(rtf_error_set(&e, RTF_EPARSE, "x.json:%d: bad %s", 14, "radius"), RTF_EPARSE);
  ck_assert_str_eq(e.msg, "x.json:14: bad radius");
  ck_assert_int_eq(rtf_error_prefix(&e, e.status, "loading %s", "lens"), RTF_EPARSE);
  ck_assert_str_eq(e.msg, "loading lens: x.json:14: bad radius");
  ck_assert_int_eq(e.status, RTF_EPARSE);
  /* Without an rtf_error the status still comes back: a failure whose caller
   * passed NULL must not turn into RTF_OK on its way up. */
  ck_assert_int_eq(rtf_error_prefix(NULL, RTF_EIO, "writing %s", "x.bin"), RTF_EIO);
  ck_assert_int_eq(rtf_error_set(NULL, RTF_EIO, "ignored"), RTF_EIO);
  ck_assert_str_eq(rtf_strerror(RTF_ENOMEM), "out of memory");
}
END_TEST

START_TEST(atomic_write_keeps_old_file_on_failure) {
  char dir[] = "/tmp/rtf-test-XXXXXX";
  ck_assert_ptr_nonnull(mkdtemp(dir));
  char path[256];
  snprintf(path, sizeof path, "%s/out.txt", dir);
  rtf_outfile o;
  rtf_error e;
  ck_assert_int_eq(rtf_outfile_open(&o, path, &e), RTF_OK);
  fputs("first\n", o.fp);
  ck_assert_int_eq(rtf_outfile_commit(&o, &e), RTF_OK);
  /* An abandoned second write leaves the first intact. */
  ck_assert_int_eq(rtf_outfile_open(&o, path, &e), RTF_OK);
  fputs("second, half", o.fp);
  rtf_outfile_abort(&o);
  char *data;
  ck_assert_int_eq(rtf_read_file(path, &data, NULL, &e), RTF_OK);
  ck_assert_str_eq(data, "first\n");
  rtf_free(data);
  /* A folder that does not exist: clear error, nothing created. */
  char bad[300];
  snprintf(bad, sizeof bad, "%s/no/such/out.txt", dir);
  ck_assert_int_eq(rtf_outfile_open(&o, bad, &e), RTF_EIO);
  ck_assert_ptr_nonnull(strstr(e.msg, "no/such/out.txt"));
  unlink(path);
  rmdir(dir);
}
END_TEST

START_TEST(rng_repeatable_and_uniform) {
  rtf_rng a, b;
  rtf_rng_seed(&a, 42, 7);
  rtf_rng_seed(&b, 42, 7);
  for (int i = 0; i < 100; i++) ck_assert_uint_eq(rtf_rng_next(&a), rtf_rng_next(&b));
  rtf_rng_seed(&b, 42, 8);
  ck_assert_uint_ne(rtf_rng_next(&a), rtf_rng_next(&b));
  /* Mean and variance of 1e5 uniforms: 1/2 and 1/12; 5 standard errors. */
  double s = 0, s2 = 0;
  const int n = 100000;
  for (int i = 0; i < n; i++) {
    double u = rtf_rng_uniform(&a);
    ck_assert(u >= 0 && u < 1);
    s += u;
    s2 += u * u;
  }
  ck_assert_double_eq_tol(s / n, 0.5, 5 * sqrt(1.0 / 12 / n));
  ck_assert_double_eq_tol(s2 / n - (s / n) * (s / n), 1.0 / 12, 0.002);
}
END_TEST

START_TEST(alloc_hook_fails_nth) {
  rtf_alloc_fail_after(2);
  void *p1 = rtf_malloc(8), *p2 = rtf_malloc(8), *p3 = rtf_malloc(8);
  ck_assert_ptr_nonnull(p1);
  ck_assert_ptr_nonnull(p2);
  ck_assert_ptr_null(p3);
  rtf_alloc_fail_after(-1);
  void *p4 = rtf_malloc(8);
  ck_assert_ptr_nonnull(p4);
  rtf_free(p1);
  rtf_free(p2);
  rtf_free(p4);
  ck_assert_ptr_null(rtf_malloc_array((size_t)-1 / 2, 4));
}
END_TEST

int main(void) {
  Suite *s = suite_create("util");
  TCase *tc = tcase_create("core");
  tcase_add_test(tc, error_messages);
  tcase_add_test(tc, atomic_write_keeps_old_file_on_failure);
  tcase_add_test(tc, rng_repeatable_and_uniform);
  tcase_add_test(tc, alloc_hook_fails_nth);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
