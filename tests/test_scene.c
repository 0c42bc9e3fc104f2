/* test_scene.c - the scene field table drives every way into a scene:
 * defaults, presets, flags, documents from a file and from the network,
 * JSON out, and --help. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "bv_scene.h"

/* The defaults are the "balanced" preset: applying it changes nothing. */
static void test_defaults_are_balanced(void **state) {
  (void)state;
  bv_scene_doc a, b;
  bv_diag d;
  bv_scene_doc_defaults(&a);
  bv_scene_doc_defaults(&b);
  assert_int_equal(bv_scene_doc_set(&b, "quality", "balanced", "--quality", &d), 0);
  assert_memory_equal(&a, &b, sizeof a);
  assert_int_equal(a.sc.width, 512);
  assert_int_equal(a.lod, -1);
  assert_int_equal(a.mode_set, 0); /* defaults leave resolve its choices */
  assert_int_equal(a.iso_set, 0);
}

/* Every flag sets its field as the document field of its name does. */
static void test_flags_equal_fields(void **state) {
  (void)state;
  static const struct {
    const char *flag, *value, *json;
  } cases[] = {
      {"width", "300", "{\"width\": 300}"},
      {"mode", "mip", "{\"mode\": \"mip\"}"},
      {"no-skip", NULL, "{\"skip\": false}"},
      {"ortho", NULL, "{\"ortho\": true}"},
      {"clip-box", "1,2,3,4,5,6", "{\"clip_box\": [1,2,3,4,5,6]}"},
      {"light", "0,0,1", "{\"light\": [0,0,1]}"},
      {"lod", "auto", "{\"lod\": \"auto\"}"},
      {"lod", "3", "{\"lod\": 3}"},
      {"time", "0", "{\"time\": 0}"},
      {"ranks-only", NULL, "{\"threads\": 1}"},
      {"no-simd", NULL, "{\"simd\": \"off\"}"},
  };
  for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
    bv_scene_doc a, b;
    bv_diag d;
    bv_scene_doc_defaults(&a);
    bv_scene_doc_defaults(&b);
    int found = 0, takes;
    for (int i = 0; i < bv_scene_flag_count(); i++) {
      const char *name = bv_scene_flag_name(i, &takes);
      if (name == NULL || strcmp(name, cases[c].flag) != 0) continue;
      found = 1;
      assert_int_equal(takes, cases[c].value != NULL);
      assert_int_equal(bv_scene_flag_apply(&a, i, cases[c].value, &d), 0);
    }
    assert_true(found);
    assert_int_equal(bv_scene_doc_parse(cases[c].json, "t", 0, BV_FROM_FILE, &b, &d), 0);
    assert_memory_equal(&a, &b, sizeof a);
  }
}

/* Who may set a field: the run's own fields not from the network. */
static void test_who_may_set(void **state) {
  (void)state;
  const char *run[] = {"{\"threads\": 2}", "{\"frames\": 2}", "{\"rotate\": 2}",
                       "{\"cache_mb\": 2}", "{\"lod\": 1}"};
  for (size_t i = 0; i < sizeof run / sizeof run[0]; i++) {
    bv_scene_doc doc;
    bv_diag d;
    bv_scene_doc_defaults(&doc);
    assert_int_equal(bv_scene_doc_parse(run[i], "scene", 0, BV_FROM_NET, &doc, &d), BV_EINVAL);
    assert_non_null(strstr(d.msg, "cannot be set from the viewer"));
    assert_int_equal(bv_scene_doc_parse(run[i], "scene", 0, BV_FROM_FILE, &doc, &d), 0);
  }
  bv_scene_doc doc;
  bv_diag d;
  bv_scene_doc_defaults(&doc);
  assert_int_equal(bv_scene_doc_parse("{\"tf\": \"x.json\"}", "scene", 0, BV_FROM_NET, &doc, &d),
                   BV_EINVAL);
  assert_non_null(strstr(d.msg, "inline"));
  assert_int_equal(
      bv_scene_doc_parse("{\"width\": 64, \"mode\": \"mip\"}", "scene", 0, BV_FROM_NET, &doc, &d),
      0);
  /* the time slider sets the step (the server checks it against the store);
   * the slice views their cursor, zoom and window, but a 3-D view does not
   * become a single slice */
  assert_int_equal(bv_scene_doc_parse("{\"time\": 3}", "scene", 0, BV_FROM_NET, &doc, &d), 0);
  assert_true(doc.sc.time == 3);
  assert_int_equal(bv_scene_doc_parse("{\"layout\": \"quad\", \"cursor\": [1, 2, 3.5], "
                                      "\"zoom\": 2}",
                                      "scene", 0, BV_FROM_NET, &doc, &d),
                   0);
  assert_true(doc.layout == BV_LAYOUT_QUAD && doc.cursor_set && doc.cursor[2] == 3.5);
  assert_true(doc.sc.slice.zoom == 2);
  assert_int_equal(bv_scene_doc_parse("{\"slice\": \"z=3\"}", "scene", 0, BV_FROM_NET, &doc, &d),
                   BV_EINVAL);
  assert_int_equal(bv_scene_doc_parse("{\"cursor\": [1, 2]}", "scene", 0, BV_FROM_NET, &doc, &d),
                   BV_EINVAL);
}

/* JSON out reads back to the same document, with every field changed. */
static void test_json_round_trip(void **state) {
  (void)state;
  bv_scene_doc a, b;
  bv_diag d;
  bv_scene_doc_defaults(&a);
  const char *doc =
      "{\"width\": 97, \"height\": 31, \"mode\": \"iso\", \"iso\": 0.1, \"azimuth\": 1e-3, "
      "\"step\": 0.3, \"interp\": \"cubic\", \"jitter\": 0.25, \"seed\": 7, \"simd\": false, "
      "\"clip_planes\": [[1,0,0,5]], \"light\": [1,2,3], \"pan\": [0.5, -1], \"lod_pixels\": 2, "
      "\"opacity_unit\": 0.7, \"isos\": [{\"value\": 3, \"color\": [1, 0, 0]}], \"time\": 0, "
      "\"tf\": {\"colors\": [[0, 1, 1, 1]], \"opacity\": [[0, 0], [1, 0.3]]}}";
  assert_int_equal(bv_scene_doc_parse(doc, "t", 0, BV_FROM_FILE, &a, &d), 0);
  char *j = bv_scene_doc_json(&a);
  assert_non_null(j);
  assert_null(strstr(j, "threads")); /* a run's own fields stay out */
  bv_scene_doc_defaults(&b);
  assert_int_equal(bv_scene_doc_parse(j, "json", 0, BV_FROM_NET, &b, &d), 0);
  b.tf_path[0] = a.tf_path[0];
  assert_memory_equal(&a.sc, &b.sc, offsetof(bv_scene, field)); /* the picture's fields */
  assert_true(a.pan[0] == b.pan[0] && a.pan[1] == b.pan[1] && a.azimuth == b.azimuth);
  free(j);
}

/* A store of one volume has one time step. */
static void test_time_checked_against_store(void **state) {
  (void)state;
  bv_header h;
  memset(&h, 0, sizeof h);
  h.vmin = 0;
  h.vmax = 1;
  bv_scene_doc doc;
  bv_diag d;
  bv_scene_doc_defaults(&doc);
  assert_int_equal(bv_scene_doc_set(&doc, "time", "1.5", "--time", &d), 0);
  assert_int_equal(bv_scene_doc_resolve(&doc, &h, 1, &d), BV_EINVAL);
  assert_non_null(strstr(d.msg, "one time step"));
  assert_int_equal(bv_scene_doc_set(&doc, "time", "-1", "--time", &d), BV_EINVAL);
  bv_scene_doc_defaults(&doc);
  assert_int_equal(bv_scene_doc_resolve(&doc, &h, 1, &d), 0);
  assert_true(doc.sc.iso == 0.5);
}

/* --help lists every flag of the table. */
static void test_help_lists_flags(void **state) {
  (void)state;
  char *buf = NULL;
  size_t len = 0;
  FILE *f = open_memstream(&buf, &len);
  assert_non_null(f);
  bv_scene_help(f);
  fclose(f);
  int takes;
  for (int i = 0; i < bv_scene_flag_count(); i++) {
    const char *name = bv_scene_flag_name(i, &takes);
    if (name == NULL) continue;
    char want[64];
    snprintf(want, sizeof want, "  --%s%s", name, takes ? " " : "");
    assert_non_null(strstr(buf, want));
  }
  assert_non_null(strstr(buf, "(default 512)"));
  free(buf);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_defaults_are_balanced),
      cmocka_unit_test(test_flags_equal_fields),
      cmocka_unit_test(test_who_may_set),
      cmocka_unit_test(test_json_round_trip),
      cmocka_unit_test(test_time_checked_against_store),
      cmocka_unit_test(test_help_lists_flags),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
