/* bv_scene_field.h - what a scene field is: one row of the table in
 * bv_scene_fields.c, from which bv_scene.c drives documents (JSON in and
 * out), command-line flags, --help, defaults, and who may set the field
 * (a scene file, the command line, a viewer over the network).
 *
 * A scalar field (integer, number, boolean, name) is stored at its offset
 * in bv_scene_doc without code of its own. A field of another shape (arrays,
 * objects) or with a side effect names its operations. */
#ifndef BV_SCENE_FIELD_H
#define BV_SCENE_FIELD_H

#include <stddef.h>

#include <cjson/cJSON.h>

#include "bv_scene.h"

typedef struct bv_name {
  const char *name;
  int value;
  int hidden; /* accepted, never listed or written */
} bv_name;

typedef enum bv_kind { BV_K_INT, BV_K_NUM, BV_K_BOOL, BV_K_NAME, BV_K_ANY } bv_kind;
typedef enum bv_slot { BV_S_NONE, BV_S_U32, BV_S_INT, BV_S_U64, BV_S_DBL, BV_S_ENUM } bv_slot;
/* Written to JSON: always, only when it differs from the default, never
 * (a run's own fields); fields with a put operation decide themselves. */
typedef enum bv_out { BV_OUT_ALWAYS, BV_OUT_CHANGED, BV_OUT_NEVER } bv_out;

typedef struct bv_field bv_field;
typedef struct bv_field_ops {
  /* The value's shape beyond the kind's (arrays, objects). */
  int (*check)(const bv_field *f, const cJSON *it, const char *name, bv_diag *d);
  /* Applies a checked value; without it the slot is stored. */
  int (*set)(const bv_field *f, bv_scene_doc *doc, const cJSON *it, const char *name, unsigned from,
             bv_diag *d);
  /* The field as JSON, NULL when it has nothing to say. */
  cJSON *(*put)(const bv_scene_doc *doc);
  /* A flag's text as the JSON value (BV_K_ANY fields). */
  int (*text)(const bv_field *f, const bv_scene_doc *doc, const char *text, const char *label,
              cJSON **out, bv_diag *d);
} bv_field_ops;

struct bv_field {
  const char *name; /* in documents */
  bv_kind kind;
  double lo, hi;        /* numbers: the range; BV_K_ANY arrays: how many numbers (lo) */
  int open;             /* 1 excludes lo, 2 excludes hi */
  const bv_name *names; /* BV_K_NAME: the names; numbers: names that stand for a value */
  bv_slot slot;
  size_t off;             /* offsetof(bv_scene_doc, ...) */
  const char *def;        /* the default, as a flag writes it; NULL: zero or unset */
  const char *flag;       /* without "--"; NULL: no flag */
  const char *flag_value; /* the flag takes no value and sets this */
  const char *arg;        /* the value in --help */
  unsigned who;           /* BV_FROM_* bits */
  bv_out out;
  const bv_field_ops *ops;
  const char *help;
};

/* The table, in the order JSON is written and --help lists it. */
extern const bv_field bv__scene_fields[];
extern const int bv__scene_nfields;
/* Further flags for fields that have one already (--ranks-only, --no-simd). */
typedef struct bv_flag_alias {
  const char *flag, *field, *value, *help;
} bv_flag_alias;
extern const bv_flag_alias bv__scene_aliases[];
extern const int bv__scene_naliases;

extern const bv_name bv__mode_names[], bv__interp_names[], bv__precision_names[];

/* bv_scene_value.c: name t's value (0), or -1 for a name it does not hold. */
int bv__name_find(const bv_name *t, const char *s, int *v);
/* Stores a checked scalar value in the field's slot (also for set
 * operations that add a side effect). */
void bv__field_store(const bv_field *f, bv_scene_doc *doc, const cJSON *it);
/* n finite numbers in the array a: 0, or BV_EINVAL naming what. */
int bv__check_numbers(const cJSON *a, int n, const char *name, const char *what, bv_diag *d);
/* v as JSON text that reads back to exactly v. */
cJSON *bv__json_exact(double v);
cJSON *bv__json_exact_array(const double *v, int n);

#endif /* BV_SCENE_FIELD_H */
