/* tcheck.h: shared test support: run a Check suite with TAP on stdout, and
 * locate the reference data and lenses. */
#ifndef RTF_TCHECK_H
#define RTF_TCHECK_H

#include <check.h>

/* Run the suite, TAP to stdout; returns the process exit status. */
int tcheck_run(Suite *s);
/* Path of a file under ../shared/reference (or $RTF_REFERENCE): static buffer. */
const char *tcheck_reference(const char *rel);
/* Path of a file under the source tree ($top_srcdir): static buffer. */
const char *tcheck_srcpath(const char *rel);

#endif
