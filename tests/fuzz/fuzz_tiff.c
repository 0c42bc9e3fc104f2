/* fuzz_tiff.c - the tiff reader (bv_source) as a fuzz target: fuzz_format.h. */
#define BV_FUZZ_FORMAT "tiff"
#define BV_FUZZ_SUFFIX ".tif"
#include "fuzz_format.h"
