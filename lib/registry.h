/* registry.h: the ray-pass methods and the greedy term selectors, each found
 * by name in one registry (lib/raypass_methods.def, lib/select_methods.def).
 * Every place that turns a name into a method, or lists the methods, goes
 * through here; nothing else compares method names. Immutable tables: safe
 * from any thread. */
#ifndef RTF_REGISTRY_H
#define RTF_REGISTRY_H

#include <stddef.h>

#include "fit.h"
#include "raypass.h"

/* Ray-pass methods, in registry order: i < rtf_raypass_method_count(). */
size_t rtf_raypass_method_count(void);
const rtf_raypass_method *rtf_raypass_method_at(size_t i); /* NULL past the end */
/* The canonical name (the JSON "method"): "minimalellipse", "circles",
 * "nnmask"; "none" for NULL (no ray-pass function). */
const char *rtf_raypass_method_id(const rtf_raypass_method *m);
/* The accepted other spelling ("ellipse") or NULL; a one-line summary. */
const char *rtf_raypass_method_alias(const rtf_raypass_method *m);
const char *rtf_raypass_method_summary(const rtf_raypass_method *m);
/* The keys the method reads from its JSON object besides "method" and
 * "intersectPlaneDistance", blank-separated ("radii sensitivities polish");
 * NULL for a method not in the registry. */
const char *rtf_raypass_method_json_keys(const rtf_raypass_method *m);
/* The method of that canonical name or alias; NULL when there is none
 * ("none" too is NULL: callers that accept it test for it first). */
const rtf_raypass_method *rtf_raypass_method_find(const char *name);
/* "minimalellipse, circles or nnmask" (last_sep NULL: " or ") into buf. */
void rtf_raypass_method_names(char *buf, size_t size, const char *last_sep);

/* Greedy selectors, the same way: names "ols", "omp". */
size_t rtf_select_method_count(void);
const rtf_select_method *rtf_select_method_at(size_t i);
const char *rtf_select_method_summary(const rtf_select_method *m);
const rtf_select_method *rtf_select_method_find(const char *name);
void rtf_select_method_names(char *buf, size_t size, const char *last_sep);

#endif
