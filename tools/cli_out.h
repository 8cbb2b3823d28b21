/* cli_out.h: output paths checked before the work, so that a fit of minutes
 * does not end in "cannot write": the folder must exist and be writable, and
 * the path must not be a folder itself. "-" (standard output) always passes. */
#ifndef RTF_CLI_OUT_H
#define RTF_CLI_OUT_H

/* RTF_EXIT_OK if `path` can be written (atomically, through a temporary file
 * in its folder); else prints "rtf CMD: OPT PATH: why" and returns the
 * runtime-failure exit status. NULL passes (no such output asked for). */
int cli_output_ok(const char *cmd, const char *opt, const char *path);

#endif
