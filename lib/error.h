/* error.h: status codes and per-call error messages of raytransfer.
 * Every fallible function returns an int status and, when given a non-NULL
 * rtf_error, fills it with a message naming the thing and the values. Thread
 * safe: no error state is global. */
#ifndef RTF_ERROR_H
#define RTF_ERROR_H

#include <stddef.h>

enum rtf_status {
  RTF_OK = 0,
  RTF_EINVAL,      /* an argument or input value is out of its domain */
  RTF_EIO,         /* a file could not be opened, read or written */
  RTF_EPARSE,      /* a file is malformed (message has file:line or JSON path) */
  RTF_ENOMEM,      /* an allocation failed */
  RTF_ENOCONV,     /* an iteration did not converge */
  RTF_ERANGE,      /* a query lies outside the domain a model was built on */
  RTF_ERANK,       /* a least-squares problem is rank deficient */
  RTF_EUNSUPPORTED /* a valid request this build or format cannot do */
};

#define RTF_ERROR_MSG_MAX 512

typedef struct rtf_error {
  int status;
  char msg[RTF_ERROR_MSG_MAX];
} rtf_error;

/* Short name of a status code ("invalid argument", ...); never NULL. */
const char *rtf_strerror(int status);

/* Record status and a printf-style message in err (if non-NULL); returns
 * status so that callers can write `return rtf_error_set(err, ...)`. */
int rtf_error_set(rtf_error *err, int status, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Put "prefix: " in front of the message already in err (if non-NULL) and
 * record status there: the caller adds context such as a file name to the
 * failure `status` of a call it made. Returns status whether or not err is
 * NULL, so `return rtf_error_prefix(err, st, "%s", path);` never turns a
 * failure into RTF_OK. */
int rtf_error_prefix(rtf_error *err, int status, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Reset err to RTF_OK with an empty message. */
void rtf_error_clear(rtf_error *err);

#endif
