/* fuzz_raytext.c: libFuzzer target for the Zemax-macro text reader: any input
 * gives a data set that keeps every invariant and writes and reads back the
 * same, or a clear error; never a crash, a leak or undefined behaviour. */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raydata.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  rtf_raydata *rd = NULL, *back = NULL;
  rtf_error e;
  if (rtf_raydata_parse_text((const char *)data, size, "fuzz.txt", &rd, &e) != RTF_OK) {
    if (rd || !e.msg[0]) abort(); /* failure must leave nothing and say why */
    return 0;
  }
  if (rtf_raydata_check(rd, &e) != RTF_OK) abort();
  /* What was read writes and reads back to the same rays. */
  char *buf = NULL;
  size_t len = 0;
  FILE *fp = open_memstream(&buf, &len);
  if (!fp || rtf_raydata_print_text(rd, fp, &e) != RTF_OK) abort();
  fclose(fp);
  if (rtf_raydata_parse_text(buf, len, "back.txt", &back, &e) != RTF_OK) abort();
  free(buf);
  if (back->n != rd->n || back->nheights != rd->nheights) abort();
  for (size_t i = 0; i < rd->n; i++)
    if (memcmp(&back->in.oy[i], &rd->in.oy[i], sizeof(double)) ||
        memcmp(&back->out.dz[i], &rd->out.dz[i], sizeof(double)) ||
        back->pass[i] != rd->pass[i] || back->height[i] != rd->height[i])
      abort();
  rtf_raydata_free(back);
  rtf_raydata_free(rd);
  return 0;
}
