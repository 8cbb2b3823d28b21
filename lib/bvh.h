/* bvh.h: the bounding volume hierarchy behind rtf_scene_intersect (private to
 * the library: scene.c builds it, the scene owns it). Built once with binned
 * surface-area splits, then read-only. */
#ifndef RTF_BVH_H
#define RTF_BVH_H

#include "scene.h"

/* Build over every primitive of `s` (also fills s->bounds). */
int rtf_bvh_build(rtf_scene *s, rtf_bvh **bvh, rtf_error *err);
void rtf_bvh_free(rtf_bvh *bvh);

#endif
