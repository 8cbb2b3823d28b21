/* cli_warn.c: warnings of lenses and models on stderr (cli_warn.h). */
#include "cli_warn.h"

#include <stdio.h>

enum { MAX_WARN = 32 };

void cli_lens_warnings(const char *cmd, const rtf_lens *lens) {
  static char w[MAX_WARN][RTF_ERROR_MSG_MAX];
  size_t n = rtf_lens_warnings(lens, w, MAX_WARN);
  for (size_t i = 0; i < n; i++) fprintf(stderr, "rtf %s: warning: %s\n", cmd, w[i]);
}

void cli_model_warnings(const char *cmd, const rtf_model *model) {
  static char w[MAX_WARN][RTF_ERROR_MSG_MAX];
  size_t n = rtf_model_warnings(model, w, MAX_WARN);
  for (size_t i = 0; i < n; i++) fprintf(stderr, "rtf %s: warning: %s\n", cmd, w[i]);
  if (n == MAX_WARN && model->nread_warnings > n)
    fprintf(stderr, "rtf %s: warning: %zu more not shown\n", cmd, model->nread_warnings - n);
}

void cli_eval_lens_warnings(const char *cmd, const rtf_model *model, const rtf_lens *lens) {
  static char w[MAX_WARN][RTF_ERROR_MSG_MAX];
  size_t n = rtf_eval_lens_warnings(model, lens, w, MAX_WARN);
  for (size_t i = 0; i < n; i++) fprintf(stderr, "rtf %s: warning: %s\n", cmd, w[i]);
}
