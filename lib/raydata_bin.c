/* raydata_bin.c: the binary format of a ray data set: a fixed little-endian
 * header (magic "RTFRAYS", version, byte-order mark, counts, geometry, plan),
 * the lens name, then the twelve double columns, the pass bytes and the height
 * indices (101 bytes a ray). Bit for bit the same set as the text format, a
 * third of its size and read without parsing; the reader refuses what the text
 * reader does. */
#include "raydata.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "fileio.h"
#include "raydata_impl.h"

const unsigned char rd_bin_magic[8] = {'R', 'T', 'F', 'R', 'A', 'Y', 'S', 0};
#define BIN_VERSION 1u
#define BIN_BOM 0x01020304u
/* Byte offsets of the fixed header (all little-endian). */
enum {
  OFF_MAGIC = 0,        /* 8 bytes */
  OFF_VERSION = 8,      /* u32 */
  OFF_BOM = 12,         /* u32 0x01020304 */
  OFF_NRAYS = 16,       /* u64 */
  OFF_NHEIGHTS = 24,    /* u64 height groups */
  OFF_THICKNESS = 32,   /* f64 */
  OFF_OFFIN = 40,       /* f64 */
  OFF_OFFOUT = 48,      /* f64 */
  OFF_OUTPUT = 56,      /* u32 rtf_raydata_surface */
  OFF_FAILED = 60,      /* u32 failed_have_input */
  OFF_SPHR = 64,        /* f64 */
  OFF_SPHC = 72,        /* f64 */
  OFF_WAVE = 80,        /* f64 */
  OFF_PLAN_H = 88,      /* u64 */
  OFF_PLAN_R = 96,      /* u64 */
  OFF_PLAN_F = 104,     /* u64 */
  OFF_PLAN_MAXH = 112,  /* f64 */
  OFF_PLAN_MARGIN = 120,/* f64 */
  OFF_NAMELEN = 128,    /* u32 */
  OFF_RESERVED = 132,   /* u32, 0 */
  BIN_HEADER = 136,     /* version 1: then the name, then the columns */
  /* Version 2 (written only for a set of rays from a film disc,
   * plan.film_radius_mm > 0; anything else is still written as version 1): */
  OFF_PLAN_FILMD = 136, /* f64 plan.film_distance_mm */
  OFF_PLAN_FILMR = 144, /* f64 plan.film_radius_mm */
  BIN_HEADER2 = 152     /* then the name, then the columns */
};
#define BIN_BYTES_PER_RAY (12 * 8 + 1 + 4)

static void put_u32(unsigned char *p, uint32_t v) {
  for (int i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i));
}
static void put_u64(unsigned char *p, uint64_t v) {
  for (int i = 0; i < 8; i++) p[i] = (unsigned char)(v >> (8 * i));
}
static void put_f64(unsigned char *p, double d) {
  uint64_t v;
  memcpy(&v, &d, 8);
  put_u64(p, v);
}
static uint32_t get_u32(const unsigned char *p) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; i--) v = (v << 8) | p[i];
  return v;
}
static uint64_t get_u64(const unsigned char *p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; i--) v = (v << 8) | p[i];
  return v;
}
static double get_f64(const unsigned char *p) {
  uint64_t v = get_u64(p);
  double d;
  memcpy(&d, &v, 8);
  return d;
}

int rtf_raydata_write_bin(const rtf_raydata *rd, const char *path, rtf_error *err) {
  int st = rtf_raydata_check(rd, err);
  if (st != RTF_OK) return rtf_error_prefix(err, st, "%s", path);
  rtf_outfile of;
  st = rtf_outfile_open(&of, path, err);
  if (st != RTF_OK) return st;
  if ((st = rtf_raydata_print_bin(rd, of.fp, err)) != RTF_OK) {
    rtf_outfile_abort(&of);
    return rtf_error_prefix(err, st, "%s", path);
  }
  return rtf_outfile_commit(&of, err);
}

int rtf_raydata_print_bin(const rtf_raydata *rd, FILE *fp, rtf_error *err) {
  int st = rtf_raydata_check(rd, err);
  if (st != RTF_OK) return st;
  size_t namelen = rd->name ? strlen(rd->name) : 0;
  if (namelen > UINT32_MAX) return rtf_error_set(err, RTF_EINVAL, "lens name too long");
  unsigned char h[BIN_HEADER2];
  memset(h, 0, sizeof h);
  int v2 = rd->plan.film_radius_mm > 0;
  memcpy(h + OFF_MAGIC, rd_bin_magic, 8);
  put_u32(h + OFF_VERSION, v2 ? 2u : BIN_VERSION);
  put_u32(h + OFF_BOM, BIN_BOM);
  put_u64(h + OFF_NRAYS, rd->n);
  put_u64(h + OFF_NHEIGHTS, rd->nheights);
  put_f64(h + OFF_THICKNESS, rd->thickness_mm);
  put_f64(h + OFF_OFFIN, rd->planeoffsetinput_mm);
  put_f64(h + OFF_OFFOUT, rd->planeoffsetoutput_mm);
  put_u32(h + OFF_OUTPUT, (uint32_t)rd->output);
  put_u32(h + OFF_FAILED, (uint32_t)(rd->failed_have_input != 0));
  put_f64(h + OFF_SPHR, rd->sphere_radius_mm);
  put_f64(h + OFF_SPHC, rd->sphere_centre_mm);
  put_f64(h + OFF_WAVE, rd->wavelength_nm);
  put_u64(h + OFF_PLAN_H, rd->plan.heights);
  put_u64(h + OFF_PLAN_R, rd->plan.rings);
  put_u64(h + OFF_PLAN_F, rd->plan.angle_factor);
  put_f64(h + OFF_PLAN_MAXH, rd->plan.max_height_mm);
  put_f64(h + OFF_PLAN_MARGIN, rd->plan.margin);
  put_u32(h + OFF_NAMELEN, (uint32_t)namelen);
  if (v2) {
    put_f64(h + OFF_PLAN_FILMD, rd->plan.film_distance_mm);
    put_f64(h + OFF_PLAN_FILMR, rd->plan.film_radius_mm);
  }
  fwrite(h, 1, v2 ? (size_t)BIN_HEADER2 : (size_t)BIN_HEADER, fp);
  if (namelen) fwrite(rd->name, 1, namelen, fp);
  /* Columns through a fixed buffer: the byte order is explicit, the memory
   * use bounded. */
  unsigned char buf[8 * 1024];
  double *c[12];
  rd_columns(rd, c);
  for (int j = 0; j < 12; j++) {
    for (size_t i = 0; i < rd->n;) {
      size_t k = 0;
      for (; i < rd->n && k + 8 <= sizeof buf; i++, k += 8) put_f64(buf + k, c[j][i]);
      fwrite(buf, 1, k, fp);
    }
  }
  fwrite(rd->pass, 1, rd->n, fp);
  for (size_t i = 0; i < rd->n;) {
    size_t k = 0;
    for (; i < rd->n && k + 4 <= sizeof buf; i++, k += 4) put_u32(buf + k, rd->height[i]);
    fwrite(buf, 1, k, fp);
  }
  return ferror(fp) ? rtf_error_set(err, RTF_EIO, "write failed") : RTF_OK;
}

int rtf_raydata_parse_bin(const void *data, size_t len, const char *source, rtf_raydata **out,
                          rtf_error *err) {
  *out = NULL;
  if (!source) source = "(memory)";
  const unsigned char *p = data;
  if (!p || len == 0) return rtf_error_set(err, RTF_EPARSE, "%s: empty file", source);
  if (len < 8 || memcmp(p, rd_bin_magic, 8) != 0)
    return rtf_error_set(err, RTF_EPARSE, "%s: not a raytransfer binary ray file (bad magic)",
                         source);
  if (len < BIN_HEADER)
    return rtf_error_set(err, RTF_EPARSE, "%s: truncated header: %zu bytes of %d", source, len,
                         BIN_HEADER);
  uint32_t version = get_u32(p + OFF_VERSION);
  if (version != BIN_VERSION && version != 2)
    return rtf_error_set(err, RTF_EPARSE, "%s: byte %d: format version %u, this build reads %u and 2",
                         source, OFF_VERSION, version, BIN_VERSION);
  const size_t hdr = version == 2 ? BIN_HEADER2 : BIN_HEADER;
  if (len < hdr)
    return rtf_error_set(err, RTF_EPARSE, "%s: truncated header: %zu bytes of %zu", source, len, hdr);
  uint32_t bom = get_u32(p + OFF_BOM);
  if (bom != BIN_BOM)
    return rtf_error_set(err, RTF_EPARSE,
                         "%s: byte %d: byte-order check 0x%08x, expected 0x%08x (written "
                         "big-endian or corrupt)", source, OFF_BOM, bom, BIN_BOM);
  uint64_t n = get_u64(p + OFF_NRAYS), nh = get_u64(p + OFF_NHEIGHTS);
  uint32_t namelen = get_u32(p + OFF_NAMELEN);
  if (get_u32(p + OFF_RESERVED) != 0)
    return rtf_error_set(err, RTF_EPARSE, "%s: byte %d: reserved field is not 0", source,
                         OFF_RESERVED);
  size_t body = len - hdr;
  if (namelen > body)
    return rtf_error_set(err, RTF_EPARSE, "%s: truncated: name of %u bytes but %zu bytes follow "
                         "the header", source, namelen, body);
  body -= namelen;
  if (n > body / BIN_BYTES_PER_RAY || n * BIN_BYTES_PER_RAY != body)
    return rtf_error_set(err, RTF_EPARSE,
                         "%s: %zu bytes of ray data, but %llu rays need %llu bytes (truncated or "
                         "wrong count)", source, body, (unsigned long long)n,
                         (unsigned long long)n * BIN_BYTES_PER_RAY);
  if (nh > n)
    return rtf_error_set(err, RTF_EPARSE, "%s: %llu height groups for %llu rays", source,
                         (unsigned long long)nh, (unsigned long long)n);
  uint32_t kind = get_u32(p + OFF_OUTPUT), failed = get_u32(p + OFF_FAILED);
  if (kind > RTF_RAYDATA_FRONT)
    return rtf_error_set(err, RTF_EPARSE, "%s: byte %d: output surface kind %u is not 0-2",
                         source, OFF_OUTPUT, kind);
  if (failed > 1)
    return rtf_error_set(err, RTF_EPARSE, "%s: byte %d: failed-rays flag %u is not 0 or 1",
                         source, OFF_FAILED, failed);
  uint64_t ph = get_u64(p + OFF_PLAN_H), pr = get_u64(p + OFF_PLAN_R),
           pf = get_u64(p + OFF_PLAN_F);
  if (ph > SIZE_MAX || pr > SIZE_MAX || pf > SIZE_MAX)
    return rtf_error_set(err, RTF_EPARSE, "%s: plan counts too large", source);

  rtf_raydata *rd;
  int st = rtf_raydata_new((size_t)n, &rd, err);
  if (st != RTF_OK) return st;
  rd->thickness_mm = get_f64(p + OFF_THICKNESS);
  rd->planeoffsetinput_mm = get_f64(p + OFF_OFFIN);
  rd->planeoffsetoutput_mm = get_f64(p + OFF_OFFOUT);
  rd->output = (rtf_raydata_surface)kind;
  rd->failed_have_input = (int)failed;
  rd->sphere_radius_mm = get_f64(p + OFF_SPHR);
  rd->sphere_centre_mm = get_f64(p + OFF_SPHC);
  rd->wavelength_nm = get_f64(p + OFF_WAVE);
  rd->plan.heights = (size_t)ph;
  rd->plan.rings = (size_t)pr;
  rd->plan.angle_factor = (size_t)pf;
  rd->plan.max_height_mm = get_f64(p + OFF_PLAN_MAXH);
  rd->plan.margin = get_f64(p + OFF_PLAN_MARGIN);
  if (version == 2) {
    rd->plan.film_distance_mm = get_f64(p + OFF_PLAN_FILMD);
    rd->plan.film_radius_mm = get_f64(p + OFF_PLAN_FILMR);
    if (!(isfinite(rd->plan.film_radius_mm) && rd->plan.film_radius_mm > 0 && isfinite(rd->plan.film_distance_mm))) {
      rtf_raydata_free(rd);
      return rtf_error_set(err, RTF_EPARSE, "%s: byte %d: film disc (distance %g mm, radius %g mm) is not finite "
                           "and positive", source, OFF_PLAN_FILMD, rd->plan.film_distance_mm, rd->plan.film_radius_mm);
    }
  }
  if (namelen) {
    rd->name = rtf_malloc((size_t)namelen + 1);
    if (!rd->name) {
      rtf_raydata_free(rd);
      return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", source);
    }
    memcpy(rd->name, p + hdr, namelen);
    rd->name[namelen] = '\0';
    if (memchr(rd->name, 0, namelen)) {
      rtf_raydata_free(rd);
      return rtf_error_set(err, RTF_EPARSE, "%s: byte %zu: lens name contains a NUL byte", source, hdr);
    }
  }
  const unsigned char *q = p + hdr + namelen;
  double *c[12];
  rd_columns(rd, c);
  for (int j = 0; j < 12; j++)
    for (size_t i = 0; i < n; i++, q += 8) c[j][i] = get_f64(q);
  memcpy(rd->pass, q, (size_t)n);
  q += n;
  for (size_t i = 0; i < n; i++, q += 4) rd->height[i] = get_u32(q);
  rd->n = rd->in.n = rd->out.n = (size_t)n;
  rd->nheights = (size_t)nh;
  st = rtf_raydata_check(rd, err);
  if (st != RTF_OK) {
    rtf_raydata_free(rd);
    return rtf_error_prefix(err, RTF_EPARSE, "%s", source);
  }
  *out = rd;
  return RTF_OK;
}
