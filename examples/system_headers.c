/* system_headers.c: raytransfer's installed headers next to the C library's.
 * glibc has an <error.h> of its own (error(3)); raytransfer's is reached only
 * as <raytransfer/error.h>, so both declare what they should in one program.
 * `make installcheck` builds it with -Werror against the installed headers.
 *
 *   cc system_headers.c $(pkg-config --cflags --libs raytransfer) */
#include <error.h>
#include <stdio.h>

#include <raytransfer/rtf.h>

int main(void) {
  /* glibc's error(3): a prototype that raytransfer's error.h does not have. */
  void (*report)(int, int, const char *, ...) = error;
  rtf_error e;
  int st = rtf_error_set(&e, RTF_EINVAL, "%s", "a raytransfer message");
  printf("%s: %s (glibc error() at %p)\n", rtf_strerror(st), e.msg, (void *)report);
  return st == RTF_EINVAL ? 0 : 1;
}
