/* fuzz_view.c - a viewer client's message (bv_view_message). An accepted
 * probe is a finite point; an accepted scene message must leave a scene the
 * renderer and the viewer accept, and the scene's JSON (what the page's "copy scene" and every
 * refined frame carry) must read back to the same scene: its JSON again, byte for byte. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bv_fuzz.h"
#include "bv_scene.h"
#include "bv_view_msg.h"

int bv_fuzz_run(const uint8_t *data, size_t size, bv_diag *d) {
  bv_scene_doc doc, back;
  bv_scene_doc_defaults(&doc);
  doc.sc.tf.ncolor = 1; /* what bv_scene_doc_resolve gives a store: a transfer function */
  doc.sc.tf.nalpha = 1;
  double probe[3];
  int is_probe = 0;
  int rc = bv_view_message((const char *)data, size, &doc, probe, &is_probe, d);
  if (rc != 0) return rc;
  if (is_probe && !(isfinite(probe[0]) && isfinite(probe[1]) && isfinite(probe[2]))) {
    fprintf(stderr, "accepted probe is not a finite point\n");
    abort();
  }
  const bv_scene *sc = &doc.sc;
  if ((uint64_t)sc->width * sc->height > BV_VIEW_MAX_PIXELS || sc->tile < 1 || !(sc->step > 0) ||
      !(sc->ert > 0 && sc->ert <= 1) || !(sc->jitter >= 0 && sc->jitter <= 1) ||
      !isfinite(sc->iso) || !(doc.fov > 0 && doc.fov < 179) || doc.frames != 1 ||
      sc->threads != 0 || doc.tf_path[0] != '\0' || !isfinite(doc.pan[0]) ||
      !isfinite(doc.pan[1]) || !isfinite(doc.cursor[0]) || !isfinite(doc.cursor[1]) ||
      !isfinite(doc.cursor[2]) || (unsigned)doc.layout > BV_LAYOUT_QUAD) {
    fprintf(stderr, "accepted message leaves a value out of range\n");
    abort();
  }
  char *j1 = bv_scene_doc_json(&doc);
  if (j1 == NULL) return BV_ENOMEM;
  bv_scene_doc_defaults(&back);
  bv_diag e;
  if (bv_scene_doc_parse(j1, "json", 0, BV_FROM_NET, &back, &e) != 0) {
    fprintf(stderr, "the scene's JSON does not read back: %s\n%s\n", e.msg, j1);
    abort();
  }
  char *j2 = bv_scene_doc_json(&back);
  if (j2 == NULL || strcmp(j1, j2) != 0) {
    fprintf(stderr, "the scene's JSON reads back to another scene:\n%s\n%s\n", j1,
            j2 ? j2 : "(null)");
    abort();
  }
  free(j1);
  free(j2);
  return 0;
}

BV_FUZZ_MAIN
