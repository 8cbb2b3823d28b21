/* error.c: status names and message formatting; messages are truncated, never
 * overflowed. */
#include "error.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

const char *rtf_strerror(int status) {
  switch (status) {
  case RTF_OK: return "success";
  case RTF_EINVAL: return "invalid argument";
  case RTF_EIO: return "input/output error";
  case RTF_EPARSE: return "parse error";
  case RTF_ENOMEM: return "out of memory";
  case RTF_ENOCONV: return "did not converge";
  case RTF_ERANGE: return "outside the domain";
  case RTF_ERANK: return "rank deficient";
  case RTF_EUNSUPPORTED: return "unsupported";
  default: return "unknown error";
  }
}

int rtf_error_set(rtf_error *err, int status, const char *fmt, ...) {
  if (err) {
    va_list ap;
    err->status = status;
    va_start(ap, fmt);
    vsnprintf(err->msg, sizeof err->msg, fmt, ap);
    va_end(ap);
  }
  return status;
}

int rtf_error_prefix(rtf_error *err, int status, const char *fmt, ...) {
  if (!err) return status;
  err->status = status;
  char pre[RTF_ERROR_MSG_MAX], old[RTF_ERROR_MSG_MAX];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(pre, sizeof pre, fmt, ap);
  va_end(ap);
  memcpy(old, err->msg, sizeof old);
  size_t lp = strlen(pre), lo = strlen(old), cap = sizeof err->msg - 1, k = 0;
  for (size_t i = 0; i < lp && k < cap; i++) err->msg[k++] = pre[i];
  for (size_t i = 0; i < 2 && k < cap; i++) err->msg[k++] = ": "[i];
  for (size_t i = 0; i < lo && k < cap; i++) err->msg[k++] = old[i];
  err->msg[k] = '\0';
  return status;
}

void rtf_error_clear(rtf_error *err) {
  if (err) {
    err->status = RTF_OK;
    err->msg[0] = '\0';
  }
}
