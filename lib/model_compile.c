/* model_compile.c: rtf_model_compile, a model's polynomials as generated C
 * (rtf_polyeval_write_c) compiled when the model is loaded, so that
 * rtf_model_apply_batch runs them at the speed of generated C without the
 * caller building anything. Invariant: a wavelength's polyfn is either NULL
 * or a function rtf_model_set_poly_fn accepted, from the shared object in its
 * polylib, which the model closes when it is freed.
 *
 * The compiled object is cached under a name that is a hash of everything
 * that decides it (the C source with its coefficients, the compiler, the
 * flags), written under a temporary name and renamed, so a cache shared by
 * processes never shows a half-written object, and a hit costs one dlopen.
 * Where no compiler can be run the model is left as it was, on the built-in
 * evaluator. */
#define _GNU_SOURCE
#include "model.h"

#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <spawn.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "alloc.h"

extern char **environ;

/* FNV-1a, 64 bits: a cache key, not a defence (the object is checked against
 * the built-in evaluator when it is set, see rtf_model_set_poly_fn). */
static uint64_t fnv(uint64_t h, const char *s, size_t n) {
  for (size_t i = 0; i < n; i++) h = (h ^ (unsigned char)s[i]) * 1099511628211ull;
  return h;
}

/* mkdir -p for the cache folder, private to the user (0700). */
static int make_dirs(const char *dir) {
  char p[1024];
  size_t n = strlen(dir);
  if (n == 0 || n >= sizeof p) return -1;
  memcpy(p, dir, n + 1);
  for (size_t i = 1; i <= n; i++)
    if (p[i] == '/' || p[i] == 0) {
      char c = p[i];
      p[i] = 0;
      if (mkdir(p, 0700) != 0 && errno != EEXIST) return -1;
      p[i] = c;
    }
  struct stat st;
  return stat(dir, &st) == 0 && S_ISDIR(st.st_mode) ? 0 : -1;
}

/* The cache folder: the argument, else $RTF_CACHE_DIR, else
 * $XDG_CACHE_HOME/raytransfer, else $HOME/.cache/raytransfer. */
static int cache_dir(const char *arg, char *out, size_t len) {
  const char *e;
  int k;
  if (arg && *arg)
    k = snprintf(out, len, "%s", arg);
  else if ((e = getenv("RTF_CACHE_DIR")) && *e)
    k = snprintf(out, len, "%s", e);
  else if ((e = getenv("XDG_CACHE_HOME")) && *e)
    k = snprintf(out, len, "%s/raytransfer", e);
  else if ((e = getenv("HOME")) && *e)
    k = snprintf(out, len, "%s/.cache/raytransfer", e);
  else
    return -1;
  return k < 0 || (size_t)k >= len ? -2 : 0;
}

int rtf_model_cache_dir(const char *arg, char *out, size_t len, rtf_error *err) {
  if (!out || len == 0) return rtf_error_set(err, RTF_EINVAL, "rtf_model_cache_dir: no room");
  out[0] = 0;
  int k = cache_dir(arg, out, len);
  if (k == -1)
    return rtf_error_set(err, RTF_EUNSUPPORTED,
                         "no cache folder for compiled models (set RTF_CACHE_DIR or HOME)");
  if (k == -2) {
    out[0] = 0;
    return rtf_error_set(err, RTF_EINVAL, "the cache folder's path is longer than %zu bytes",
                         len - 1);
  }
  return RTF_OK;
}

/* Run argv with stdout and stderr to /dev/null (the library never prints);
 * 0 when it ran and exited 0. */
static int run_quiet(char *const argv[]) {
  posix_spawn_file_actions_t fa;
  if (posix_spawn_file_actions_init(&fa) != 0) return -1;
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
  pid_t pid;
  int rc = posix_spawnp(&pid, argv[0], &fa, NULL, argv, environ);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0) return -1;
  int status;
  while (waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) return -1;
  return WIFEXITED(status) && WEXITSTATUS(status) == 0 ? 0 : -1;
}

/* One wavelength: source in memory, key, cached object or a fresh compile,
 * load, check. */
static int compile_wl(rtf_model *m, size_t wi, const char *dir, const char *cc, rtf_error *err) {
  rtf_model_wl *w = &m->wl[wi];
  /* The function name cannot be known before the source, which contains
   * it: write with a fixed name and hash that (the name is in no other
   * object loaded with RTLD_LOCAL). */
  static const char name[] = "rtf_compiled_polynomials";
  char *src = NULL;
  size_t srclen = 0;
  FILE *f = open_memstream(&src, &srclen);
  if (!f) return rtf_error_set(err, RTF_ENOMEM, "model %s: out of memory", m->name);
  int st = rtf_polyeval_write_c(w->ev, name, NULL, f, err);
  if (fclose(f) != 0 && !st) st = rtf_error_set(err, RTF_ENOMEM, "model %s: out of memory", m->name);
  if (st) {
    free(src);
    return st;
  }
  /* AVX2 and FMA where this processor has them, decided now, at run time;
   * the flags are part of the key, so a cache shared with an older machine
   * holds both objects. */
  const char *isa = "";
#if defined(__x86_64__) && defined(__GNUC__)
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) isa = "-mavx2 -mfma";
#endif
  uint64_t h = fnv(1469598103934665603ull, src, srclen);
  h = fnv(h, cc, strlen(cc) + 1);
  h = fnv(h, isa, strlen(isa) + 1);
  char so[1200], tmp[1210], csrc[1200];
  snprintf(so, sizeof so, "%s/rtf-%016llx.so", dir, (unsigned long long)h);
  void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
  if (!lib) {
    snprintf(csrc, sizeof csrc, "%s/rtf-%016llx-XXXXXX.c", dir, (unsigned long long)h);
    int fd = mkstemps(csrc, 2);
    if (fd < 0) {
      free(src);
      return rtf_error_set(err, RTF_EIO, "model %s: cannot write in the cache folder %s: %s",
                           m->name, dir, strerror(errno));
    }
    size_t off = 0;
    while (off < srclen) {
      ssize_t k = write(fd, src + off, srclen - off);
      if (k <= 0) break;
      off += (size_t)k;
    }
    close(fd);
    free(src);
    src = NULL;
    snprintf(tmp, sizeof tmp, "%s.so", csrc);
    char *argv[12];
    int a = 0;
    argv[a++] = (char *)cc;
    argv[a++] = (char *)"-std=gnu99";
    argv[a++] = (char *)"-O2";
    argv[a++] = (char *)"-fPIC";
    argv[a++] = (char *)"-shared";
    if (*isa) argv[a++] = (char *)"-mavx2", argv[a++] = (char *)"-mfma";
    argv[a++] = (char *)"-o";
    argv[a++] = tmp;
    argv[a++] = csrc;
    argv[a] = NULL;
    int ok = off == srclen && run_quiet(argv) == 0;
    unlink(csrc);
    if (!ok) {
      unlink(tmp);
      return rtf_error_set(err, RTF_EUNSUPPORTED,
                           "model %s: the C compiler '%s' could not build the polynomials "
                           "(no compiler, or it failed): the built-in evaluator stays",
                           m->name, cc);
    }
    if (rename(tmp, so) != 0) {
      unlink(tmp);
      return rtf_error_set(err, RTF_EIO, "model %s: cannot store %s: %s", m->name, so,
                           strerror(errno));
    }
    lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (!lib)
      return rtf_error_set(err, RTF_EIO, "model %s: cannot load %s: %s", m->name, so, dlerror());
  }
  free(src);
  void *sym = dlsym(lib, name);
  rtf_poly_batch_fn fn;
  if (!sym) {
    dlclose(lib);
    return rtf_error_set(err, RTF_EIO, "model %s: %s holds no %s", m->name, so, name);
  }
  memcpy(&fn, &sym, sizeof fn);
  /* the same check as for any function handed in: a stale or foreign
   * object in the cache is refused, and the model keeps what it had */
  if ((st = rtf_model_set_poly_fn(m, wi, fn, err))) {
    dlclose(lib);
    return st;
  }
  if (w->polylib) dlclose(w->polylib);
  w->polylib = lib;
  return RTF_OK;
}

int rtf_model_compile(rtf_model *m, const char *dir_arg, size_t *ncompiled, rtf_error *err) {
  if (ncompiled) *ncompiled = 0;
  if (!m) return rtf_error_set(err, RTF_EINVAL, "rtf_model_compile: no model");
  char dir[1024];
  int k = cache_dir(dir_arg, dir, sizeof dir);
  if (k == -1)
    return rtf_error_set(err, RTF_EUNSUPPORTED,
                         "model %s: no cache folder (give one, or set RTF_CACHE_DIR or HOME): "
                         "the built-in evaluator stays",
                         m->name);
  if (k == -2)
    return rtf_error_set(err, RTF_EIO,
                         "model %s: the cache folder's path is longer than %zu bytes: the "
                         "built-in evaluator stays",
                         m->name, sizeof dir - 1);
  if (make_dirs(dir) != 0)
    return rtf_error_set(err, RTF_EIO, "model %s: cannot create the cache folder %s: %s", m->name,
                         dir, strerror(errno));
  const char *cc = getenv("RTF_CC");
  if (!cc || !*cc) cc = getenv("CC");
  if (!cc || !*cc) cc = "cc";
  for (size_t i = 0; i < m->nwl; i++) {
    int st = compile_wl(m, i, dir, cc, err);
    if (st) return st;
    if (ncompiled) (*ncompiled)++;
  }
  return RTF_OK;
}
