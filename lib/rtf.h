/* rtf.h: the umbrella header of raytransfer: include this to get every module. */
#ifndef RTF_H
#define RTF_H

#include "error.h"
#include "alloc.h"
#include "fileio.h"
#include "rng.h"
#include "lens.h"
#include "trace.h"
#include "mapper.h"
#include "raydata.h"
#include "poly.h"
#include "lsq.h"
#include "fit.h"
#include "nlls.h"
#include "raypass.h"
#include "boundary.h"
#include "relillum.h"
#include "model.h"
#include "build.h"
#include "evaluate.h"
#include "refine.h"
#include "sweep.h"
#include "choose.h"
#include "image.h"
#include "scene.h"
#include "camera.h"
#include "render.h"
#include "esf.h"

#endif
