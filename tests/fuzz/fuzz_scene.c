/* fuzz_scene.c - the scene document parser. An accepted scene must hold
 * values the renderer accepts. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "bv_fuzz.h"
#include "bv_scene.h"

int bv_fuzz_run(const uint8_t *data, size_t size, bv_diag *d) {
  char *s = bv_fuzz_cstr(data, size);
  if (s == NULL) return BV_ENOMEM;
  bv_scene_doc doc;
  bv_scene_doc_defaults(&doc);
  int rc = bv_scene_doc_parse(s, "scene", 0, BV_FROM_FILE, &doc, d);
  free(s);
  if (rc != 0) return rc;
  const bv_scene *sc = &doc.sc;
  if (sc->width < 1 || sc->width > 16384 || sc->height < 1 || sc->height > 16384 || sc->tile < 1 ||
      !(sc->step > 0) || !(sc->ert > 0 && sc->ert <= 1) || !(sc->jitter >= 0 && sc->jitter <= 1) ||
      !isfinite(sc->iso) || !(doc.fov > 0 && doc.fov < 179) || doc.frames < 1 || sc->threads < 0) {
    fprintf(stderr, "accepted scene holds a value out of range\n");
    abort();
  }
  return 0;
}

BV_FUZZ_MAIN
