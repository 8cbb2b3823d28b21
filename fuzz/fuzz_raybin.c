/* fuzz_raybin.c: libFuzzer target for the binary ray data reader: any input
 * gives a data set that keeps every invariant, or a clear error; never a
 * crash, a leak or undefined behaviour. */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "raydata.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  rtf_raydata *rd = NULL;
  rtf_error e;
  if (rtf_raydata_parse_bin(data, size, "fuzz.bin", &rd, &e) != RTF_OK) {
    if (rd || !e.msg[0]) abort();
    return 0;
  }
  if (rtf_raydata_check(rd, &e) != RTF_OK) abort();
  size_t b, en;
  for (size_t h = 0; h < rd->nheights; h++)
    if (rtf_raydata_height_range(rd, h, &b, &en, &e) != RTF_OK || b >= en) abort();
  /* Written again, the image is the same bytes (the format has no slack). */
  char *buf = NULL;
  size_t len = 0;
  FILE *fp = open_memstream(&buf, &len);
  if (!fp || rtf_raydata_print_bin(rd, fp, &e) != RTF_OK) abort();
  fclose(fp);
  if (len != size || memcmp(buf, data, size)) abort();
  free(buf);
  rtf_raydata_free(rd);
  return 0;
}
