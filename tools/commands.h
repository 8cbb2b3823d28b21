/* commands.h: the rtf subcommands, one line each: RTF_COMMAND(word, function,
 * summary). Each function lives in tools/rtf_<word>.c. Keep alphabetical. */

