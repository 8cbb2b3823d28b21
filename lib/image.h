/* image.h: linear floating-point RGB images and their files: PNG (sRGB-encoded,
 * 8 bits, for people) and PFM (linear float, for comparisons). Pixels are kept
 * row by row from the top-left corner, three floats per pixel; an image is plain
 * data, safe to read from many threads. Every write is atomic (fileio.h). */
#ifndef RTF_IMAGE_H
#define RTF_IMAGE_H

#include <stddef.h>
#include "error.h"

typedef struct rtf_image {
  size_t width, height;
  float *px; /* 3 * width * height floats: R, G, B of (x, y) at 3 * (y * width + x) */
} rtf_image;

/* Allocate a black image. width and height must be positive and their product
 * must fit in memory; free with rtf_image_free. */
int rtf_image_new(size_t width, size_t height, rtf_image **img, rtf_error *err);
/* Free an image; NULL is a no-op. */
void rtf_image_free(rtf_image *img);

/* Write an 8-bit sRGB PNG: each linear value is multiplied by `scale`, clamped
 * to [0, 1] and encoded with the sRGB transfer curve. Errors: RTF_EIO (the
 * message names the path), RTF_ENOMEM. */
int rtf_image_write_png(const rtf_image *img, const char *path, double scale, rtf_error *err);

/* Write a colour PFM ("PF", little-endian, rows bottom to top as the format
 * says). Errors: RTF_EIO. */
int rtf_image_write_pfm(const rtf_image *img, const char *path, rtf_error *err);

/* Read a PFM file ("PF" colour or "Pf" grey, which is copied to the three
 * channels; either byte order). Errors: RTF_EIO, RTF_EPARSE naming the path
 * and what is wrong, RTF_ENOMEM. */
int rtf_image_read_pfm(const char *path, rtf_image **img, rtf_error *err);

/* sRGB transfer curve of a linear value in [0, 1]. */
double rtf_image_srgb_encode(double linear);

#endif
