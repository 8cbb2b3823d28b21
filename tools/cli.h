/* cli.h: what every rtf subcommand shares: the command signature, checked
 * number parsing, ranges and lists, error reporting with the usage exit code. */
#ifndef RTF_CLI_H
#define RTF_CLI_H

#include <stddef.h>
#include <stdio.h>
#include "error.h"
#include "outsurf.h"

#define RTF_EXIT_OK 0
#define RTF_EXIT_FAIL 1  /* runtime failure */
#define RTF_EXIT_USAGE 2 /* bad command line */

/* argv[0] is the subcommand word ("lens"); `prog` is "rtf lens". */
typedef int (*rtf_cmd_fn)(int argc, char **argv);

/* Print "rtf <cmd>: <message>" to stderr; return RTF_EXIT_USAGE. */
int cli_usage_error(const char *cmd, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* Print "rtf <cmd>: <err->msg>" to stderr; return RTF_EXIT_FAIL. */
int cli_fail(const char *cmd, const rtf_error *err);

/* Checked parsing: the whole string must be a finite number in range.
 * Return 0 on success, else print a usage error naming `opt` and return -1. */
int cli_double(const char *cmd, const char *opt, const char *s, double lo, double hi, double *v);
int cli_ulong(const char *cmd, const char *opt, const char *s, unsigned long lo,
              unsigned long hi, unsigned long *v);
/* Comma-separated doubles ("1000,1200"): at most max values. */
int cli_doubles(const char *cmd, const char *opt, const char *s, double *v, size_t max,
                size_t *n);
/* Integer ranges and lists: "4-16", "5-200:5", "3,5,9" and mixtures "1-4,8".
 * Values are appended to *v (caller frees with free()); at most 100000. */
int cli_range(const char *cmd, const char *opt, const char *s, long lo, long hi, long **v,
              size_t *n);

/* Is the option `a` equal to `name`, and does it have a value? For
 * "--flag VALUE" style: returns the value and advances *i, or prints a usage
 * error and sets *bad. "--flag=VALUE" is accepted too. */
const char *cli_value(const char *cmd, int argc, char **argv, int *i, const char *name,
                      int *bad);
/* Does argv[i] name `name` (exactly, or as "--name=...")? */
int cli_is(const char *arg, const char *name);

/* Write the CSV comment header: "# raytransfer VERSION", "# command: ...",
 * and any extra lines given (each without the leading '#'). */
void cli_csv_header(FILE *fp, int argc, char **argv);

/* A comma-separated list of ray-pass functions (names from the registry,
 * registry.h) into v (room for max), *n of them; a usage error for an
 * unknown, repeated or missing name or more than max. */
struct rtf_raypass_method;
int cli_raypass_list(const char *cmd, const char *s, const struct rtf_raypass_method **v,
                     size_t max, size_t *n);
/* The same for greedy selectors ("ols,omp"). */
struct rtf_select_method;
int cli_selector_list(const char *cmd, const char *s, const struct rtf_select_method **v,
                      size_t max, size_t *n);

/* An old spelling was used: say on stderr what replaces it (once per run
 * and spelling is enough; the option still works). */
void cli_alias_note(const char *cmd, const char *old, const char *now);

/* The recipe flags (recipe.h; `rtf --help` lists them): if argv[*i] is one,
 * apply it to r and advance *i past its value. Returns 1 when it was one,
 * 0 when it is not, -1 after printing a usage error. `skip` lists flags the
 * command parses itself (lists in sweep and choose), NULL-terminated. */
struct rtf_recipe;
int cli_recipe_flag(const char *cmd, int argc, char **argv, int *i, struct rtf_recipe *r,
                    const char *const *skip);

/* Under parity a dense fit of degree d may hold exactly the terms of degree
 * d - 1 (x, y, dx, dy take odd total degrees only, z and dz even ones): 1
 * when it does, for the outputs fitted (with_z: z and dz too), from the
 * parity term lists the fit itself uses; 0 otherwise or without parity. */
int cli_parity_same_as_below(int degree, int parity, int with_z);

/* Strip trailing slashes from a folder path in place ("sweep/" -> "sweep";
 * "/" stays). */
void cli_trim_dir(char *path);

/* Whether progress should be shown: stderr is a terminal, or forced. */
int cli_progress_wanted(int forced);

/* --output-surface of the commands that trace a lens (trace, sweep, choose):
 * 1 when the user gave none, or "auto" last (outsurf.h then chooses for the
 * lens), 0 when another surface or --output-sphere was given. */
int cli_surface_auto(int argc, char **argv);
int cli_output_surface_resolve(const char *cmd, const rtf_lens *lens, double wavelength_nm,
                               int is_auto, rtf_raydata_plan *plan);
/* The same for commands whose recipe carries the surface (sweep, choose): the
 * choice for plan with the recipe's keys goes into base->output. */
int cli_output_surface_resolve_base(const char *cmd, const rtf_lens *lens, double wavelength_nm,
                                    int is_auto, struct rtf_recipe *base, const rtf_raydata_plan *plan);
/* When `m`'s ray-pass function was chosen by --raypass auto, one line to fp:
 * "rtf CMD: ray-pass auto chose radial; misclassified (held out): ..." with
 * every candidate, from the model's provenance. Nothing otherwise. */
struct rtf_model;
void cli_print_raypass_auto(FILE *fp, const char *cmd, const struct rtf_model *m);
/* --compile, shared by the commands that load a model to evaluate it (eval,
 * esf, relillum, render; rtf --help lists it): wanted when the flag was
 * given or RTF_COMPILE is set to anything but "" or "0". */
int cli_compile_wanted(int flag);
/* rtf_model_load, then, when `compile`, rtf_model_compile into the default
 * cache folder, with one line on stderr either way: "rtf CMD: PATH:
 * polynomials compiled (N wavelengths), cached in DIR", or "rtf CMD:
 * --compile: REASON; the built-in evaluator is used" (the model is loaded
 * all the same: compiling only changes speed). Fails only as the load does. */
int cli_model_load(const char *cmd, const char *path, int compile, struct rtf_model **m,
                   rtf_error *err);
/* The --compile paragraph of each such command's --help. */
#define CLI_COMPILE_HELP                                                                 \
  "  --compile         compile the model's polynomials as generated C when it is\n"      \
  "                    loaded (the same as RTF_COMPILE=1 in the environment): the\n"    \
  "                    C compiler $RTF_CC, else $CC, else cc; objects cached in\n"      \
  "                    $RTF_CACHE_DIR, else $XDG_CACHE_HOME/raytransfer, else\n"        \
  "                    ~/.cache/raytransfer (a model loaded again costs one dlopen);\n" \
  "                    without a working compiler it says so on stderr and the\n"       \
  "                    built-in evaluator is used; results agree to rounding\n"


#endif
