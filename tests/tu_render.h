/* tu_render.h - helpers shared by the renderer's tests. */
#ifndef TU_RENDER_H
#define TU_RENDER_H

#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>

#include <cmocka.h>

#include "bv_gen.h"
#include "bv_render.h"
#include "bv_store.h"
#include "bv_writer.h"

/* Builds dir/name from a generated shape and opens it on MPI_COMM_SELF.
 * spacing may be NULL (1, 1, 1). Fails the test on error. */
bv_store *tu_make_store(const char *dir, const char *name, bv_gen_shape shape,
                        const uint64_t dims[3], bv_type type, double value, uint32_t B,
                        const double spacing[3]);
/* The same from any slice source; origin may be NULL (0, 0, 0). */
bv_store *tu_make_store_fn(const char *dir, const char *name, const uint64_t dims[3], bv_type type,
                           uint32_t B, const double spacing[3], const double origin[3],
                           bv_slice_fn fn, void *ctx);
/* Colour c and opacity a at every value. */
void tu_tf_const(bv_tf *tf, double c, double a);
/* One frame (malloc'd RGBA); *depth too when depth is not NULL. */
float *tu_render(bv_store *s, const bv_scene *sc, const bv_camera *cam, float **depth);
/* Orthographic camera looking along -axis (0: x, 1: y, 2: z) at the volume. */
void tu_axis_camera(const bv_header *h, int axis, bv_camera *cam);
/* Fails unless every channel of n RGBA pixels is finite and within [0, 1]. */
void tu_check_finite(const float *img, size_t n);

/* The folder a renderer test program keeps its stores in (made by
 * tu_render_main). */
extern char *tu_dir;
/* A renderer test program's main: MPI started as one rank alone (without the
 * launcher's cost), tu_dir made, the group run, tu_dir removed, MPI ended.
 * Returns the number of failed tests. */
int tu_render_main(int *argc, char ***argv, const struct CMUnitTest *tests, size_t n);
#define TU_RENDER_MAIN(tests)                                                                      \
  tu_render_main(&argc, &argv, (tests), sizeof(tests) / sizeof((tests)[0]))

#endif
