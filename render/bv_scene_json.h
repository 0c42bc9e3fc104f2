/* bv_scene_json.h - scene documents: a JSON object of render settings.
 *
 * Fields: width, height, tile, threads, frames (integers); step, ert, iso,
 * jitter, seed, azimuth, elevation, distance, fov, rotate, cache_mb
 * (numbers); mode, interp, precision, quality (strings); ortho, skip,
 * prefer_neighbors (booleans); tf (a transfer-function object, or a file
 * name). A "quality" preset is applied before the other fields, so they
 * override it. Unknown fields, wrong types and values out of range are
 * refused with a message naming the field. */
#ifndef BV_SCENE_JSON_H
#define BV_SCENE_JSON_H

#include "bv_error.h"
#include "bv_render.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct bv_scene_doc {
  bv_scene sc;                  /* in: the defaults; out: with the document applied */
  double azimuth, elevation, distance, fov, rotate, cache_mb;
  int ortho, frames;
  int iso_set, mode_set;        /* out: the document set iso / mode */
  char tf_path[1024];           /* out: "tf" named a file ("" otherwise) */
} bv_scene_doc;

/* Applies the JSON text to doc. name labels messages (a file name).
 * keep_preset: ignore the document's "quality" (a flag chose one). */
int bv_scene_doc_parse(const char *json, const char *name, int keep_preset, bv_scene_doc *doc,
                       bv_diag *d);

/* Checks value v for the numeric scene field name against the same type and
 * range a document gets (for command-line flags): 0, or BV_EINVAL with d
 * saying what is expected, e.g. "expected [1, 16384]". */
int bv_scene_field_check(const char *name, double v, bv_diag *d);

/* Names to enums: 0, or -1 for an unknown name. */
int bv_mode_parse(const char *s, bv_mode *m);
int bv_interp_parse(const char *s, bv_interp *i);
int bv_precision_parse(const char *s, bv_precision *p);

#ifdef __cplusplus
}
#endif

#endif
