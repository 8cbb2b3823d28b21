/* alloc.c: counted allocation with an optional failure after N allocations. */
#include "alloc.h"

#include <jansson.h>
#include <stdint.h>
#include <stdlib.h>

static long fail_after = -1; /* < 0: never fail */
static long count;
static _Thread_local unsigned long failures; /* per thread: see rtf_alloc_failures */

static int should_fail(void) {
  count++;
  if (fail_after < 0) return 0;
  if (fail_after == 0) return 1;
  fail_after--;
  return 0;
}

/* Count a failed allocation (injected or real) and pass the result on. */
static void *counted(void *p) {
  if (!p) failures++;
  return p;
}

void *rtf_malloc(size_t n) { return counted(should_fail() ? NULL : malloc(n ? n : 1)); }

void *rtf_calloc(size_t c, size_t s) {
  return counted(should_fail() ? NULL : calloc(c ? c : 1, s ? s : 1));
}

void *rtf_realloc(void *p, size_t n) { return counted(should_fail() ? NULL : realloc(p, n ? n : 1)); }

unsigned long rtf_alloc_failures(void) { return failures; }

void rtf_free(void *p) { free(p); }

void *rtf_malloc_array(size_t c, size_t s) {
  if (s && c > SIZE_MAX / s) return NULL;
  return rtf_malloc(c * s);
}

static void *json_hook_malloc(size_t n) { return rtf_malloc(n); }

long rtf_alloc_fail_after(long n) {
  long made = count;
  count = 0;
  fail_after = n;
  json_set_alloc_funcs(json_hook_malloc, free);
  return made;
}
