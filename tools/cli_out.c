/* cli_out.c: output paths checked before the work (cli_out.h). */
#include "cli_out.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "cli.h"

int cli_output_ok(const char *cmd, const char *opt, const char *path) {
  if (!path || !strcmp(path, "-")) return RTF_EXIT_OK;
  struct stat st;
  if (stat(path, &st) == 0 && S_ISDIR(st.st_mode)) {
    fprintf(stderr, "rtf %s: %s %s: is a folder, not a file\n", cmd, opt, path);
    return RTF_EXIT_FAIL;
  }
  /* The folder the file goes in: what the atomic write needs. */
  char dir[4096];
  const char *slash = strrchr(path, '/');
  if (!slash) snprintf(dir, sizeof dir, ".");
  else if (slash == path) snprintf(dir, sizeof dir, "/");
  else snprintf(dir, sizeof dir, "%.*s", (int)(slash - path), path);
  if (stat(dir, &st) != 0) {
    fprintf(stderr, "rtf %s: %s %s: folder %s: %s\n", cmd, opt, path, dir, strerror(errno));
    return RTF_EXIT_FAIL;
  }
  if (!S_ISDIR(st.st_mode)) {
    fprintf(stderr, "rtf %s: %s %s: %s is not a folder\n", cmd, opt, path, dir);
    return RTF_EXIT_FAIL;
  }
  if (access(dir, W_OK | X_OK) != 0) {
    fprintf(stderr, "rtf %s: %s %s: folder %s is not writable: %s\n", cmd, opt, path, dir,
            strerror(errno));
    return RTF_EXIT_FAIL;
  }
  return RTF_EXIT_OK;
}
