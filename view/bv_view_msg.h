/* bv_view_msg.h - what a viewer client may say, checked before anything is
 * done with it (the fuzz target fuzz_view_msg drives this alone).
 *
 * A text message is one JSON object, {"scene": {...}} whose scene fields are
 * those of a scene document (bv_scene.h: the same names, types and ranges,
 * through the same table), applied on top of the viewer's current scene,
 * or {"probe": [x, y, z]}: a point (finite voxel coordinates of level 0)
 * whose value the client asks for (the server checks it against the
 * volume).
 * Refused, with a message naming the problem: more than BV_VIEW_MSG_MAX
 * bytes, invalid UTF-8, nesting deeper than BV_VIEW_MSG_DEPTH, anything but
 * one object holding "scene" or "probe", unknown or ill-typed fields, values out of
 * range, a "tf" that is not an inline object (the server never opens a file
 * a client names), the run's own fields (threads, frames, rotate, cache_mb,
 * lod),
 * and images over BV_VIEW_MAX_PIXELS. A refused message leaves the scene as
 * it was. */
#ifndef BV_VIEW_MSG_H
#define BV_VIEW_MSG_H

#include <stddef.h>

#include "bv_error.h"
#include "bv_scene.h"

#define BV_VIEW_MSG_MAX    (1u << 20)
#define BV_VIEW_MSG_DEPTH  16
#define BV_VIEW_MAX_PIXELS (4096u * 4096u)

/* 1 when buf[0 .. len) is valid UTF-8 (no overlongs, surrogates or code
 * points past U+10FFFF). */
int bv_view_utf8_valid(const char *buf, size_t len);

/* Applies the message buf[0 .. len) (not necessarily NUL-terminated) to doc,
 * or for a probe fills probe[3] and sets *is_probe (doc unchanged): 0, or
 * BV_EINVAL with d saying why (doc unchanged). */
int bv_view_message(const char *buf, size_t len, bv_scene_doc *doc, double probe[3], int *is_probe,
                    bv_diag *d);

#endif
