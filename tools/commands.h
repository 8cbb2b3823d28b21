/* commands.h: the rtf subcommands, one line each: RTF_COMMAND(word, function,
 * summary). Each function lives in tools/rtf_<word>.c. Keep alphabetical. */

RTF_COMMAND("lens", rtf_cmd_lens, "inspect a lens prescription (rtf lens info LENS)")
RTF_COMMAND("trace", rtf_cmd_trace, "sample a lens into a ray data set (rtf trace LENS -o rays.txt)")
