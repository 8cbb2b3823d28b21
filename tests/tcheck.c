/* tcheck.c: Check runner that speaks TAP for automake's tap-driver. */
#include "tcheck.h"

#include <stdio.h>
#include <stdlib.h>

int tcheck_run(Suite *s) {
  SRunner *sr = srunner_create(s);
  srunner_set_tap(sr, "-");
  srunner_run_all(sr, CK_SILENT);
  int failed = srunner_ntests_failed(sr);
  srunner_free(sr);
  return failed ? EXIT_FAILURE : EXIT_SUCCESS;
}

static const char *join(const char *env, const char *fallback, const char *rel) {
  static _Thread_local char buf[4096];
  const char *base = getenv(env);
  snprintf(buf, sizeof buf, "%s/%s", base && *base ? base : fallback, rel);
  return buf;
}

const char *tcheck_reference(const char *rel) {
  return join("RTF_REFERENCE", "tests/reference", rel);
}

const char *tcheck_srcpath(const char *rel) { return join("top_srcdir", ".", rel); }
