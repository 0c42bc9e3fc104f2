/* fuzz_nifti.c - the nifti reader (bv_source) as a fuzz target: fuzz_format.h. */
#define BV_FUZZ_FORMAT "nifti"
#define BV_FUZZ_SUFFIX ".nii"
#include "fuzz_format.h"
