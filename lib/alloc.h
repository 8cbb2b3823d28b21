/* alloc.h: the allocator every raytransfer allocation goes through, with a
 * failure-injection hook for tests (make the N-th allocation fail). The hook is
 * the one piece of process-wide state in the library, and only tests set it. */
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
 * (n < 0 disables the hook, the default). Also routes jansson's allocations
 * through the same counter (json_set_alloc_funcs). Returns how many
 * allocations were made since the last call. Not thread safe: tests only. */
long rtf_alloc_fail_after(long n);

/* How many allocations through this allocator (rtf_malloc and friends, and
 * jansson's once the hook above is installed) have failed in the calling
 * thread. A parser compares it before and after a call into a library that
 * reports a failed allocation as something else (jansson's lexer turns it
 * into a syntax error) to return RTF_ENOMEM instead. */
unsigned long rtf_alloc_failures(void);

#endif
