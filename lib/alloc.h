/* alloc.h: the allocator every raytransfer allocation goes through, with a
 * failure-injection hook for tests (make the N-th allocation fail). The hook
 * and its allocation count are the one piece of process-wide state in the
 * library; both are atomic, so allocating from many threads at once is safe,
 * and only tests set the hook. */
#ifndef RTF_ALLOC_H
#define RTF_ALLOC_H

#include <stddef.h>

void *rtf_malloc(size_t n);
void *rtf_calloc(size_t count, size_t size);
void *rtf_realloc(void *p, size_t n);
void rtf_free(void *p);
/* n * size with overflow check: NULL when it does not fit in size_t. */
void *rtf_malloc_array(size_t count, size_t size);

/* Test hook: after `n` more successful allocations, every allocation fails
 * (n < 0 disables the hook, the default). Returns how many allocations were
 * attempted, by all threads, since the last call. The count and the budget
 * are shared by every thread, so a test that needs the N-th allocation to be
 * the same one on every run makes it from one thread. The first call also
 * routes jansson's allocations through this allocator (json_set_alloc_funcs):
 * make it before other threads use jansson. Tests only. */
long rtf_alloc_fail_after(long n);

/* How many allocations through this allocator (rtf_malloc and friends, and
 * jansson's once the hook above is installed) have failed in the calling
 * thread. A parser compares it before and after a call into a library that
 * reports a failed allocation as something else (jansson's lexer turns it
 * into a syntax error) to return RTF_ENOMEM instead. */
unsigned long rtf_alloc_failures(void);

#endif
