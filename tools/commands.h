/* commands.h: the rtf subcommands, one line each: RTF_COMMAND(word, function,
 * summary). Each function lives in tools/rtf_<word>.c. Keep alphabetical. */

RTF_COMMAND("choose", rtf_cmd_choose, "the cheapest model that meets a pixel tolerance on a given sensor")
RTF_COMMAND("compare", rtf_cmd_compare, "compare two renders: RMSE, PSNR, a row profile, a difference image")
RTF_COMMAND("cond", rtf_cmd_cond, "condition numbers of the dense fits of a data set, degree by degree (CSV)")
RTF_COMMAND("esf", rtf_cmd_esf, "geometric edge-spread function of a lens by ray casting")
RTF_COMMAND("eval", rtf_cmd_eval, "judge a model against the exact lens or a data set")
RTF_COMMAND("fit", rtf_cmd_fit, "fit an RTF model to ray data sets (dense or sparse)")
RTF_COMMAND("lens", rtf_cmd_lens, "inspect a lens prescription (rtf lens info LENS)")
RTF_COMMAND("model", rtf_cmd_model, "inspect a model (rtf model info MODEL.json)")
RTF_COMMAND("relillum", rtf_cmd_relillum, "relative illumination of a lens or a model (CSV)")
RTF_COMMAND("render", rtf_cmd_render, "path-trace a pbrt-v4 subset scene through a pinhole, exact lens or RTF")
RTF_COMMAND("sweep", rtf_cmd_sweep, "fit dense and sparse models over ranges and chart speed against accuracy")
RTF_COMMAND("trace", rtf_cmd_trace, "sample a lens into a ray data set (rtf trace LENS -o rays.txt)")
