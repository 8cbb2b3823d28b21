/* warn.c: warning lists and the unknown-key check of JSON readers (warn_impl.h).
 * A warning never changes what is read; it only says what was not. */
#include "warn_impl.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "alloc.h"

int warn_add(warn_list *w, rtf_error *err, const char *fmt, ...) {
  if (w->n == w->cap) {
    size_t cap = w->cap ? 2 * w->cap : 4;
    void *p = rtf_realloc(w->msg, cap * sizeof *w->msg);
    if (!p) return rtf_error_set(err, RTF_ENOMEM, "out of memory for a warning");
    w->msg = p;
    w->cap = cap;
  }
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(w->msg[w->n++], RTF_ERROR_MSG_MAX, fmt, ap);
  va_end(ap);
  return RTF_OK;
}

/* Edit distance (insertions, deletions, substitutions; letters compared
 * without case), up to 63 characters of each word: enough to rank keys. */
static size_t distance(const char *a, const char *b) {
  size_t la = strlen(a), lb = strlen(b);
  if (la > 63) la = 63;
  if (lb > 63) lb = 63;
  size_t row[64];
  for (size_t j = 0; j <= lb; j++) row[j] = j;
  for (size_t i = 1; i <= la; i++) {
    size_t diag = row[0];
    row[0] = i;
    for (size_t j = 1; j <= lb; j++) {
      char ca = a[i - 1], cb = b[j - 1];
      if (ca >= 'A' && ca <= 'Z') ca = (char)(ca - 'A' + 'a');
      if (cb >= 'A' && cb <= 'Z') cb = (char)(cb - 'A' + 'a');
      size_t best = diag + (ca != cb);
      if (row[j] + 1 < best) best = row[j] + 1;
      if (row[j - 1] + 1 < best) best = row[j - 1] + 1;
      diag = row[j];
      row[j] = best;
    }
  }
  return row[lb];
}

/* The known key nearest to `key`: a known key that begins the unknown one
 * ("abbe" in "abbe_number") or that it begins wins, then the smallest edit
 * distance; ties go to the first listed. */
static const char *nearest(const char *key, const char *const *known, size_t n) {
  const char *best = NULL;
  size_t bd = (size_t)-1;
  for (size_t i = 0; i < n; i++) {
    size_t lk = strlen(known[i]), lu = strlen(key);
    int prefix = lk <= lu ? strncmp(key, known[i], lk) == 0 : strncmp(known[i], key, lu) == 0;
    size_t d = prefix ? 0 : 1 + distance(key, known[i]);
    if (d < bd) bd = d, best = known[i];
  }
  return best;
}

int warn_unknown_keys(warn_list *w, const json_t *obj, const char *const *known, size_t nknown,
                      const char *path, rtf_error *err) {
  const char *key;
  json_t *v;
  json_object_foreach((json_t *)obj, key, v) {
    (void)v;
    size_t i = 0;
    while (i < nknown && strcmp(key, known[i]) != 0) i++;
    if (i < nknown) continue;
    /* Quote at most 40 bytes of the key; a key is UTF-8 that jansson checked,
     * but control characters are shown as escapes. */
    char q[4 * 40 + 1];
    size_t k = 0;
    for (const unsigned char *p = (const unsigned char *)key; *p && p - (const unsigned char *)key < 40; p++) {
      if (*p < 0x20 || *p == 0x7f) k += (size_t)snprintf(q + k, sizeof q - k, "\\x%02X", *p);
      else q[k++] = (char)*p;
    }
    q[k] = '\0';
    int st = warn_add(w, err, "%s: unknown key \"%s%s\" ignored (nearest known key: \"%s\")", path, q,
                      strlen(key) > 40 ? "..." : "", nearest(key, known, nknown));
    if (st) return st;
  }
  return RTF_OK;
}

size_t warn_copy(const warn_list *w, char (*msgs)[RTF_ERROR_MSG_MAX], size_t max) {
  for (size_t i = 0; i < w->n && i < max; i++) memcpy(msgs[i], w->msg[i], RTF_ERROR_MSG_MAX);
  return w->n;
}

void warn_free(warn_list *w) {
  rtf_free(w->msg);
  w->msg = NULL;
  w->n = w->cap = 0;
}
