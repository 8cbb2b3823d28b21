/* registry.c: the ray-pass methods and greedy selectors found by name. Each
 * registry is a const table expanded from its .def list, so that adding a
 * method touches one line here and nothing in the callers; every tool, the
 * recipe parser and the JSON readers look names up through these functions.
 * Immutable: safe from any thread. */
#include <stdio.h>
#include <string.h>

#include "fit.h"
#include "raypass_impl.h"
#include "registry.h"

#define RTF_RAYPASS_METHOD(sym, alias, summary, keys) extern const rtf_raypass_method sym;
#include "raypass_methods.def"
#undef RTF_RAYPASS_METHOD
#define RTF_SELECT_METHOD(sym, summary) extern const rtf_select_method sym;
#include "select_methods.def"
#undef RTF_SELECT_METHOD

typedef struct raypass_entry {
  const rtf_raypass_method *m;
  const char *alias, *summary, *keys;
} raypass_entry;

static const raypass_entry raypass_reg[] = {
#define RTF_RAYPASS_METHOD(sym, alias, summary, keys) {&sym, alias, summary, keys},
#include "raypass_methods.def"
#undef RTF_RAYPASS_METHOD
};

typedef struct select_entry {
  const rtf_select_method *m;
  const char *summary;
} select_entry;

static const select_entry select_reg[] = {
#define RTF_SELECT_METHOD(sym, summary) {&sym, summary},
#include "select_methods.def"
#undef RTF_SELECT_METHOD
};

#define NRAYPASS (sizeof raypass_reg / sizeof raypass_reg[0])
#define NSELECT (sizeof select_reg / sizeof select_reg[0])

size_t rtf_raypass_method_count(void) { return NRAYPASS; }

const rtf_raypass_method *rtf_raypass_method_at(size_t i) {
  return i < NRAYPASS ? raypass_reg[i].m : NULL;
}

const char *rtf_raypass_method_id(const rtf_raypass_method *m) { return m ? m->name : "none"; }

static const raypass_entry *raypass_entry_of(const rtf_raypass_method *m) {
  for (size_t i = 0; i < NRAYPASS; i++)
    if (raypass_reg[i].m == m) return &raypass_reg[i];
  return NULL;
}

const char *rtf_raypass_method_alias(const rtf_raypass_method *m) {
  const raypass_entry *e = raypass_entry_of(m);
  return e ? e->alias : NULL;
}

const char *rtf_raypass_method_summary(const rtf_raypass_method *m) {
  const raypass_entry *e = raypass_entry_of(m);
  return e ? e->summary : NULL;
}

const char *rtf_raypass_method_json_keys(const rtf_raypass_method *m) {
  const raypass_entry *e = raypass_entry_of(m);
  return e ? e->keys : NULL;
}

const rtf_raypass_method *rtf_raypass_method_find(const char *name) {
  if (!name) return NULL;
  for (size_t i = 0; i < NRAYPASS; i++)
    if (!strcmp(raypass_reg[i].m->name, name) ||
        (raypass_reg[i].alias && !strcmp(raypass_reg[i].alias, name)))
      return raypass_reg[i].m;
  return NULL;
}

/* "a, b or c" from n names into buf (always terminated). */
static void name_list(char *buf, size_t size, size_t n, const char *(*name)(size_t), const char *last) {
  size_t at = 0;
  if (size) buf[0] = '\0';
  for (size_t i = 0; i < n && at < size; i++) {
    const char *sep = i == 0 ? "" : i + 1 == n ? last : ", ";
    int k = snprintf(buf + at, size - at, "%s%s", sep, name(i));
    if (k < 0) break;
    at += (size_t)k;
  }
}

static const char *raypass_name_at(size_t i) { return raypass_reg[i].m->name; }
static const char *select_name_at(size_t i) { return select_reg[i].m->name; }

void rtf_raypass_method_names(char *buf, size_t size, const char *last_sep) {
  name_list(buf, size, NRAYPASS, raypass_name_at, last_sep ? last_sep : " or ");
}

size_t rtf_select_method_count(void) { return NSELECT; }

const rtf_select_method *rtf_select_method_at(size_t i) { return i < NSELECT ? select_reg[i].m : NULL; }

const char *rtf_select_method_summary(const rtf_select_method *m) {
  for (size_t i = 0; i < NSELECT; i++)
    if (select_reg[i].m == m) return select_reg[i].summary;
  return NULL;
}

const rtf_select_method *rtf_select_method_find(const char *name) {
  if (!name) return NULL;
  for (size_t i = 0; i < NSELECT; i++)
    if (!strcmp(select_reg[i].m->name, name)) return select_reg[i].m;
  return NULL;
}

void rtf_select_method_names(char *buf, size_t size, const char *last_sep) {
  name_list(buf, size, NSELECT, select_name_at, last_sep ? last_sep : " or ");
}
