/* rtf.c: the rtf command: dispatches to one subcommand per file in tools/. */
#include <stdio.h>
#include <string.h>

#include "cli.h"
#include "config.h"

#define RTF_COMMAND(word, fn, summary) int fn(int argc, char **argv);
#include "commands.h"
#undef RTF_COMMAND

static const struct {
  const char *word;
  rtf_cmd_fn fn;
  const char *summary;
} commands[] = {
#define RTF_COMMAND(word, fn, summary) {word, fn, summary},
#include "commands.h"
#undef RTF_COMMAND
};

static void help(FILE *fp) {
  fprintf(fp,
          "usage: rtf COMMAND [ARGS...]\n\n"
          "raytransfer %s: ray transfer functions (RTFs) of camera lenses: polynomial\n"
          "models of how rays leaving the sensor side of a lens leave its scene side,\n"
          "with ray-pass functions for vignetting, and a tracer to compare them.\n\n"
          "commands:\n",
          PACKAGE_VERSION);
  for (size_t i = 0; i < sizeof commands / sizeof commands[0]; i++)
    fprintf(fp, "  %-10s %s\n", commands[i].word, commands[i].summary);
  fprintf(fp, "\n'rtf COMMAND --help' explains each. Lengths in mm, angles in degrees,\n"
              "wavelengths in nm.\n");
}

int main(int argc, char **argv) {
  if (argc < 2) {
    help(stderr);
    return RTF_EXIT_USAGE;
  }
  if (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h") || !strcmp(argv[1], "help")) {
    help(stdout);
    return RTF_EXIT_OK;
  }
  if (!strcmp(argv[1], "--version")) {
    printf("raytransfer %s\n", PACKAGE_VERSION);
    return RTF_EXIT_OK;
  }
  for (size_t i = 0; i < sizeof commands / sizeof commands[0]; i++)
    if (!strcmp(argv[1], commands[i].word)) {
      int rc = commands[i].fn(argc - 1, argv + 1);
      /* Data written to standard output that did not arrive (a full disk, a
       * closed pipe) is a failure, whatever the command thought. */
      if ((fflush(stdout) != 0 || ferror(stdout)) && rc == RTF_EXIT_OK) {
        fprintf(stderr, "rtf %s: write to standard output failed\n", argv[1]);
        rc = RTF_EXIT_FAIL;
      }
      return rc;
    }
  fprintf(stderr, "rtf: unknown command '%s' (see 'rtf --help')\n", argv[1]);
  return RTF_EXIT_USAGE;
}
