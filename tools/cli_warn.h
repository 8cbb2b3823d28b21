/* cli_warn.h: printing the warnings library objects keep (the library never
 * prints): "rtf CMD: warning: MESSAGE" on stderr, one line each. */
#ifndef RTF_CLI_WARN_H
#define RTF_CLI_WARN_H

#include "lens.h"
#include "evaluate.h"
#include "model.h"

/* Every warning of a loaded lens: unknown keys, crossing surfaces. */
void cli_lens_warnings(const char *cmd, const rtf_lens *lens);
/* Every warning of a loaded model: unknown keys. */
void cli_model_warnings(const char *cmd, const rtf_model *model);
/* Why judging the model against the lens may be meaningless (evaluate.h). */
void cli_eval_lens_warnings(const char *cmd, const rtf_model *model, const rtf_lens *lens);

#endif
