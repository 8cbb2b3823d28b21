/* fileio.h: atomic file output (write to a temporary file in the target's
 * folder, then rename) and whole-file reading. A crash or a failed write
 * never leaves a half-written file in place of the previous one. */
#ifndef RTF_FILEIO_H
#define RTF_FILEIO_H

#include <stdio.h>
#include "error.h"

typedef struct rtf_outfile {
  FILE *fp;          /* write here */
  char *path;        /* final name */
  char *tmp;         /* temporary name in the same folder */
} rtf_outfile;

/* Open a temporary file next to `path` for writing ("-" means stdout, written
 * directly). On error nothing is created. */
int rtf_outfile_open(rtf_outfile *out, const char *path, rtf_error *err);
/* Flush, fsync and rename onto the final name; on any error the temporary file
 * is removed, the previous file is left intact and the error names the path. */
int rtf_outfile_commit(rtf_outfile *out, rtf_error *err);
/* Abandon: close and remove the temporary file. Safe on an unopened out. */
void rtf_outfile_abort(rtf_outfile *out);

/* Read a whole file into a NUL-terminated buffer (caller frees with rtf_free).
 * `len` (optional) gets the byte count. */
int rtf_read_file(const char *path, char **data, size_t *len, rtf_error *err);

#endif
