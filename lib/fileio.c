/* fileio.c: atomic writes by rename(2) within one folder, so readers see the
 * old file or the new one, never a mixture. */
#include "fileio.h"
#include "alloc.h"

#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static char *dupstr(const char *s) {
  size_t n = strlen(s) + 1;
  char *d = rtf_malloc(n);
  if (d) memcpy(d, s, n);
  return d;
}

int rtf_outfile_open(rtf_outfile *out, const char *path, rtf_error *err) {
  memset(out, 0, sizeof *out);
  if (!path || !*path) return rtf_error_set(err, RTF_EINVAL, "empty output file name");
  if (strcmp(path, "-") == 0) {
    out->fp = stdout;
    return RTF_OK;
  }
  size_t n = strlen(path);
  out->path = dupstr(path);
  out->tmp = rtf_malloc(n + 16);
  if (!out->path || !out->tmp) {
    rtf_free(out->path);
    rtf_free(out->tmp);
    memset(out, 0, sizeof *out);
    return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", path);
  }
  memcpy(out->tmp, path, n);
  /* mkstemp's template: ".tmp." and six placeholder letters it replaces. */
  memcpy(out->tmp + n, ".tmp.", 5);
  memset(out->tmp + n + 5, 'X', 6);
  out->tmp[n + 11] = '\0';
  int fd = mkstemp(out->tmp);
  if (fd < 0) {
    int e = errno;
    rtf_free(out->path);
    rtf_free(out->tmp);
    memset(out, 0, sizeof *out);
    return rtf_error_set(err, RTF_EIO, "%s: cannot create: %s", path, strerror(e));
  }
  /* mkstemp makes the file 0600; a finished file gets the usual 0666 & ~umask. */
  mode_t um = umask(0);
  umask(um);
  if (fchmod(fd, 0666 & ~um) != 0) { /* not fatal: the data are what matter */ }
  out->fp = fdopen(fd, "wb");
  if (!out->fp) {
    int e = errno;
    close(fd);
    unlink(out->tmp);
    rtf_free(out->path);
    rtf_free(out->tmp);
    memset(out, 0, sizeof *out);
    return rtf_error_set(err, RTF_EIO, "%s: cannot open: %s", path, strerror(e));
  }
  return RTF_OK;
}

int rtf_outfile_commit(rtf_outfile *out, rtf_error *err) {
  if (!out->fp) return rtf_error_set(err, RTF_EINVAL, "output file not open");
  if (!out->tmp) { /* stdout */
    int bad = fflush(out->fp) != 0 || ferror(out->fp);
    out->fp = NULL;
    return bad ? rtf_error_set(err, RTF_EIO, "standard output: write failed") : RTF_OK;
  }
  int e = 0;
  if (fflush(out->fp) != 0 || ferror(out->fp)) e = errno ? errno : EIO;
  if (!e && fsync(fileno(out->fp)) != 0 && errno != EINVAL) e = errno;
  if (fclose(out->fp) != 0 && !e) e = errno ? errno : EIO;
  out->fp = NULL;
  if (!e && rename(out->tmp, out->path) != 0) e = errno;
  int st = RTF_OK;
  if (e) {
    unlink(out->tmp);
    st = rtf_error_set(err, RTF_EIO, "%s: write failed (%s); previous file left unchanged",
                       out->path, strerror(e));
  }
  rtf_free(out->path);
  rtf_free(out->tmp);
  memset(out, 0, sizeof *out);
  return st;
}

void rtf_outfile_abort(rtf_outfile *out) {
  if (out->fp && out->tmp) {
    fclose(out->fp);
    unlink(out->tmp);
  }
  rtf_free(out->path);
  rtf_free(out->tmp);
  memset(out, 0, sizeof *out);
}

int rtf_read_file(const char *path, char **data, size_t *len, rtf_error *err) {
  *data = NULL;
  if (len) *len = 0;
  FILE *fp = fopen(path, "rb");
  if (!fp) return rtf_error_set(err, RTF_EIO, "%s: cannot open: %s", path, strerror(errno));
  size_t cap = 65536, n = 0;
  char *buf = rtf_malloc(cap);
  if (!buf) {
    fclose(fp);
    return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", path);
  }
  for (;;) {
    if (n + 1 >= cap) {
      char *nb = rtf_realloc(buf, cap * 2);
      if (!nb) {
        rtf_free(buf);
        fclose(fp);
        return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", path);
      }
      buf = nb;
      cap *= 2;
    }
    size_t got = fread(buf + n, 1, cap - 1 - n, fp);
    n += got;
    if (got == 0) break;
  }
  int bad = ferror(fp);
  fclose(fp);
  if (bad) {
    rtf_free(buf);
    return rtf_error_set(err, RTF_EIO, "%s: read failed", path);
  }
  buf[n] = '\0';
  *data = buf;
  if (len) *len = n;
  return RTF_OK;
}
