/* image.c: RGB float images, PNG through libpng (its errors come back through
 * setjmp, its memory through rtf_malloc) and PFM by hand. A write either
 * replaces the target completely or leaves it untouched. */
#include "image.h"

#include <math.h>
#include <png.h>
#include <setjmp.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "fileio.h"

int rtf_image_new(size_t width, size_t height, rtf_image **img, rtf_error *err) {
  *img = NULL;
  if (width == 0 || height == 0)
    return rtf_error_set(err, RTF_EINVAL, "image size %zux%zu must be positive", width, height);
  if (width > SIZE_MAX / 3 / height)
    return rtf_error_set(err, RTF_EINVAL, "image size %zux%zu is too large", width, height);
  rtf_image *im = rtf_calloc(1, sizeof *im);
  if (!im) return rtf_error_set(err, RTF_ENOMEM, "image %zux%zu: out of memory", width, height);
  im->px = rtf_calloc(3 * width * height, sizeof *im->px);
  if (!im->px) {
    rtf_free(im);
    return rtf_error_set(err, RTF_ENOMEM, "image %zux%zu: out of memory", width, height);
  }
  im->width = width;
  im->height = height;
  *img = im;
  return RTF_OK;
}

void rtf_image_free(rtf_image *img) {
  if (!img) return;
  rtf_free(img->px);
  rtf_free(img);
}

double rtf_image_srgb_encode(double v) {
  if (!(v > 0)) return 0;
  if (v >= 1) return 1;
  return v <= 0.0031308 ? 12.92 * v : 1.055 * pow(v, 1 / 2.4) - 0.055;
}

/* libpng reports a fatal error by calling this, which must not return: jump
 * back to the setjmp in write_png with the message kept for the caller. */
typedef struct png_ctx {
  jmp_buf jmp;
  char msg[200];
  int nomem; /* an allocation failed: the error is RTF_ENOMEM, not RTF_EIO */
} png_ctx;

static void png_fail(png_structp png, png_const_charp msg) {
  png_ctx *c = png_get_error_ptr(png);
  snprintf(c->msg, sizeof c->msg, "%s", msg);
  longjmp(c->jmp, 1);
}

static void png_warn(png_structp png, png_const_charp msg) {
  (void)png;
  (void)msg; /* warnings do not stop a write and the library never prints */
}

static png_voidp png_alloc(png_structp png, png_alloc_size_t n) {
  png_voidp p = rtf_malloc(n);
  png_ctx *c = png_get_mem_ptr(png);
  if (!p && c) c->nomem = 1;
  return p;
}

static void png_dealloc(png_structp png, png_voidp p) {
  (void)png;
  rtf_free(p);
}

int rtf_image_write_png(const rtf_image *img, const char *path, double scale, rtf_error *err) {
  if (!img || !img->px) return rtf_error_set(err, RTF_EINVAL, "%s: no image to write", path);
  if (img->width > 0x7fffffff / 3 || img->height > 0x7fffffff)
    return rtf_error_set(err, RTF_EINVAL, "%s: image too large for PNG", path);
  unsigned char *row = rtf_malloc(3 * img->width);
  if (!row) return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", path);
  /* Encode through a table: 4096 levels are finer than 8-bit output needs. */
  static const int levels = 4096;
  unsigned char lut[4097];
  for (int i = 0; i <= levels; i++)
    lut[i] = (unsigned char)lrint(255.0 * rtf_image_srgb_encode((double)i / levels));
  rtf_outfile out;
  int st = rtf_outfile_open(&out, path, err);
  if (st != RTF_OK) {
    rtf_free(row);
    return st;
  }
  png_ctx ctx;
  ctx.msg[0] = '\0';
  ctx.nomem = 0;
  png_structp png = png_create_write_struct_2(PNG_LIBPNG_VER_STRING, &ctx, png_fail, png_warn,
                                              &ctx, png_alloc, png_dealloc);
  png_infop info = png ? png_create_info_struct(png) : NULL;
  if (!png || !info) {
    png_destroy_write_struct(png ? &png : NULL, NULL);
    rtf_outfile_abort(&out);
    rtf_free(row);
    return rtf_error_set(err, RTF_ENOMEM, "%s: cannot start PNG writer", path);
  }
  if (setjmp(ctx.jmp)) {
    png_destroy_write_struct(&png, &info);
    rtf_outfile_abort(&out);
    rtf_free(row);
    return rtf_error_set(err, ctx.nomem ? RTF_ENOMEM : RTF_EIO, "%s: PNG write failed: %s", path,
                         ctx.msg);
  }
  png_init_io(png, out.fp);
  png_set_IHDR(png, info, (png_uint_32)img->width, (png_uint_32)img->height, 8,
               PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_set_sRGB(png, info, PNG_sRGB_INTENT_PERCEPTUAL);
  png_write_info(png, info);
  for (size_t y = 0; y < img->height; y++) {
    const float *src = img->px + 3 * y * img->width;
    for (size_t i = 0; i < 3 * img->width; i++) {
      double v = src[i] * scale;
      int k = v > 0 ? (v >= 1 ? levels : (int)lrint(v * levels)) : 0;
      row[i] = lut[k];
    }
    png_write_row(png, row);
  }
  png_write_end(png, info);
  png_destroy_write_struct(&png, &info);
  rtf_free(row);
  return rtf_outfile_commit(&out, err);
}

static int little_endian(void) {
  const uint16_t one = 1;
  return *(const unsigned char *)&one == 1;
}

static void swap4(void *p) {
  unsigned char *b = p, t;
  t = b[0], b[0] = b[3], b[3] = t;
  t = b[1], b[1] = b[2], b[2] = t;
}

int rtf_image_write_pfm(const rtf_image *img, const char *path, rtf_error *err) {
  if (!img || !img->px) return rtf_error_set(err, RTF_EINVAL, "%s: no image to write", path);
  rtf_outfile out;
  int st = rtf_outfile_open(&out, path, err);
  if (st != RTF_OK) return st;
  fprintf(out.fp, "PF\n%zu %zu\n-1.0\n", img->width, img->height);
  int swap = !little_endian();
  for (size_t yy = img->height; yy-- > 0;) {
    const float *src = img->px + 3 * yy * img->width;
    for (size_t i = 0; i < 3 * img->width; i++) {
      float v = src[i];
      if (swap) swap4(&v);
      fwrite(&v, sizeof v, 1, out.fp);
    }
  }
  return rtf_outfile_commit(&out, err);
}

/* Read one whitespace-delimited header token of at most n-1 bytes. */
static int pfm_token(const char **p, const char *end, char *tok, size_t n) {
  while (*p < end && (**p == ' ' || **p == '\t' || **p == '\r' || **p == '\n')) (*p)++;
  size_t k = 0;
  while (*p < end && !(**p == ' ' || **p == '\t' || **p == '\r' || **p == '\n')) {
    if (k + 1 >= n) return -1;
    tok[k++] = *(*p)++;
  }
  tok[k] = '\0';
  return k ? 0 : -1;
}

int rtf_image_read_pfm(const char *path, rtf_image **img, rtf_error *err) {
  *img = NULL;
  char *data;
  size_t len;
  int st = rtf_read_file(path, &data, &len, err);
  if (st != RTF_OK) return st;
  const char *p = data, *end = data + len;
  char magic[8], ws[32], hs[32], ss[64];
  if (pfm_token(&p, end, magic, sizeof magic) || (strcmp(magic, "PF") && strcmp(magic, "Pf"))) {
    rtf_free(data);
    return rtf_error_set(err, RTF_EPARSE, "%s: not a PFM file (no PF or Pf header)", path);
  }
  char *e1, *e2, *e3;
  if (pfm_token(&p, end, ws, sizeof ws) || pfm_token(&p, end, hs, sizeof hs) ||
      pfm_token(&p, end, ss, sizeof ss) || p >= end) {
    rtf_free(data);
    return rtf_error_set(err, RTF_EPARSE, "%s: truncated PFM header", path);
  }
  unsigned long w = strtoul(ws, &e1, 10), h = strtoul(hs, &e2, 10);
  double scale = strtod(ss, &e3);
  if (*e1 || *e2 || *e3 || w == 0 || h == 0 || scale == 0 || !isfinite(scale) || ws[0] == '-' ||
      hs[0] == '-') {
    rtf_free(data);
    return rtf_error_set(err, RTF_EPARSE, "%s: bad PFM header '%s %s %s'", path, ws, hs, ss);
  }
  p++; /* the single whitespace byte that ends the header */
  size_t ch = magic[1] == 'F' ? 3 : 1;
  if (w > SIZE_MAX / 4 / ch / h || (size_t)(end - p) < (size_t)w * h * ch * 4) {
    rtf_free(data);
    return rtf_error_set(err, RTF_EPARSE, "%s: PFM data is shorter than %lux%lu pixels", path, w,
                         h);
  }
  st = rtf_image_new(w, h, img, err);
  if (st != RTF_OK) {
    rtf_free(data);
    return st;
  }
  int swap = (scale < 0) != little_endian();
  for (size_t y = 0; y < h; y++) {
    float *dst = (*img)->px + 3 * (h - 1 - y) * w;
    for (size_t x = 0; x < w; x++)
      for (size_t c = 0; c < 3; c++) {
        float v;
        memcpy(&v, p + 4 * ((y * w + x) * ch + (ch == 3 ? c : 0)), 4);
        if (swap) swap4(&v);
        dst[3 * x + c] = v;
      }
  }
  rtf_free(data);
  return RTF_OK;
}
