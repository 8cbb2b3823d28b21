/* alloc.c: counted allocation with an optional failure after N allocations.
 * The count and the failure budget are atomic, so any number of threads may
 * allocate at once; no lock is taken on the way to malloc. */
#include "alloc.h"

#include <jansson.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>

static atomic_long fail_after = -1; /* < 0: never fail; else successes left */
static atomic_long count;           /* allocations since the last rtf_alloc_fail_after */
static atomic_int json_hooked;      /* jansson routed through rtf_malloc */
static _Thread_local unsigned long failures; /* per thread: see rtf_alloc_failures */

/* One allocation attempt: count it and say whether the hook makes it fail.
 * Relaxed order suffices: the count and the budget order nothing else. */
static int should_fail(void) {
  atomic_fetch_add_explicit(&count, 1, memory_order_relaxed);
  long left = atomic_load_explicit(&fail_after, memory_order_relaxed);
  while (left > 0)
    if (atomic_compare_exchange_weak_explicit(&fail_after, &left, left - 1, memory_order_relaxed,
                                              memory_order_relaxed))
      return 0;
  return left == 0;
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
  /* jansson's hook is a plain global of jansson's: set it once only, so that
   * later calls write nothing another thread may be reading. */
  if (!atomic_exchange(&json_hooked, 1)) json_set_alloc_funcs(json_hook_malloc, free);
  atomic_store(&fail_after, n < 0 ? -1 : n);
  return atomic_exchange(&count, 0);
}
