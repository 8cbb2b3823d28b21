/* warn_impl.h: what readers share to collect warnings: a growing list of
 * messages that an object keeps for its caller (the library never prints),
 * and the check of a JSON object's keys against the ones a reader knows, each
 * unknown key named with the nearest known one. Private; not installed. */
#ifndef RTF_WARN_IMPL_H
#define RTF_WARN_IMPL_H

#include <jansson.h>
#include <stddef.h>

#include "error.h"

typedef struct warn_list {
  size_t n, cap;
  char (*msg)[RTF_ERROR_MSG_MAX];
} warn_list;

/* Append a message. RTF_ENOMEM if the list cannot grow. */
int warn_add(warn_list *w, rtf_error *err, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

/* A warning for every key of obj not in known[0..nknown): "PATH: unknown key
 * "abbe_number" ignored (nearest known key: "abbe")". `path` names the object
 * (e.g. "lens.json: surfaces[3]"). RTF_ENOMEM only. */
int warn_unknown_keys(warn_list *w, const json_t *obj, const char *const *known, size_t nknown,
                      const char *path, rtf_error *err);

/* Copy up to max messages into msgs; returns how many there are in all. */
size_t warn_copy(const warn_list *w, char (*msgs)[RTF_ERROR_MSG_MAX], size_t max);

void warn_free(warn_list *w);

#endif
