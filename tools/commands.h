/* commands.h: the rtf subcommands, one line each: RTF_COMMAND(word, function,
 * summary). Each function lives in tools/rtf_<word>.c. Keep alphabetical. */

RTF_COMMAND("lens", rtf_cmd_lens, "inspect a lens prescription (rtf lens info LENS)")
RTF_COMMAND("trace", rtf_cmd_trace, "sample a lens into a ray data set (rtf trace LENS -o rays.txt)")
RTF_COMMAND("fit", rtf_cmd_fit, "fit an RTF model to ray data sets (dense or sparse)")
RTF_COMMAND("eval", rtf_cmd_eval, "judge a model against the exact lens or a data set")
RTF_COMMAND("model", rtf_cmd_model, "inspect a model (rtf model info MODEL.json)")
