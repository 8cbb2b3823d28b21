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
#include "relillum.h" /* also raypass.h */

#endif
