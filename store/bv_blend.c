/* bv_blend.c - a time between two steps: a store whose bricks are blended,
 * voxel by voxel, from the bricks of two steps' stores (bv_store.h,
 * bv_store_open_blend). It fetches nothing itself: a miss acquires the
 * brick from both steps' stores (their caches, owners and transports) and
 * keeps the blend in a cache of its own. */
#include <stdlib.h>
#include <string.h>

#include "bv_store_internal.h"

/* The view's voxels as floats into out (n of them). */
static void view_to_f32(bv_type t, const bv_brick_view *v, float *out, size_t n) {
  if (v->data == NULL) {
    for (size_t i = 0; i < n; i++) out[i] = (float)v->value;
    return;
  }
  switch (t) {
  case BV_TYPE_U8:
    for (size_t i = 0; i < n; i++) out[i] = (float)((const uint8_t *)v->data)[i];
    break;
  case BV_TYPE_U16:
    for (size_t i = 0; i < n; i++) out[i] = (float)((const uint16_t *)v->data)[i];
    break;
  case BV_TYPE_I16:
    for (size_t i = 0; i < n; i++) out[i] = (float)((const int16_t *)v->data)[i];
    break;
  default: memcpy(out, v->data, n * sizeof *out); break;
  }
}

/* dst = dst + w (b - dst), b the view's voxels (a's already in dst). */
static void blend_toward(bv_type t, const bv_brick_view *v, float w, float *dst, size_t n) {
  if (v->data == NULL) {
    const float b = (float)v->value;
    for (size_t i = 0; i < n; i++) dst[i] = dst[i] + w * (b - dst[i]);
    return;
  }
  switch (t) {
  case BV_TYPE_U8:
    for (size_t i = 0; i < n; i++)
      dst[i] = dst[i] + w * ((float)((const uint8_t *)v->data)[i] - dst[i]);
    break;
  case BV_TYPE_U16:
    for (size_t i = 0; i < n; i++)
      dst[i] = dst[i] + w * ((float)((const uint16_t *)v->data)[i] - dst[i]);
    break;
  case BV_TYPE_I16:
    for (size_t i = 0; i < n; i++)
      dst[i] = dst[i] + w * ((float)((const int16_t *)v->data)[i] - dst[i]);
    break;
  default:
    for (size_t i = 0; i < n; i++) dst[i] = dst[i] + w * (((const float *)v->data)[i] - dst[i]);
    break;
  }
}

int bv__blend_brick(bv_store *s, uint64_t id, void *dst, bv_diag *d) {
  bv_brick_view va, vb;
  int rc = bv_store_acquire(s->blend_a, id, &va, d);
  if (rc != 0) return rc;
  if ((rc = bv_store_acquire(s->blend_b, id, &vb, d)) != 0) {
    bv_store_release(s->blend_a, &va);
    return rc;
  }
  const size_t n = s->brick_bytes / sizeof(float);
  const bv_type t = bv_file_header(s->blend_a->f)->type;
  view_to_f32(t, &va, dst, n);
  blend_toward(t, &vb, s->blend_w, dst, n);
  bv_store_release(s->blend_b, &vb);
  bv_store_release(s->blend_a, &va);
  return 0;
}

/* The blend's store of one level, over a's and b's stores of that level. */
static int open_level(bv_store *a, bv_store *b, float w, const bv_file *f, const bv_file *base,
                      bv_store **out, bv_diag *d) {
  bv_store *s = calloc(1, sizeof *s);
  if (s == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", bv_file_path(f));
  pthread_mutex_init(&s->lock, NULL);
  pthread_cond_init(&s->cond, NULL);
  s->blend_a = a, s->blend_b = b, s->blend_w = w;
  s->f = f, s->base = base, s->top_shared = bv_store_top(a), s->base_shared = 1;
  s->comm = a->comm, s->rank = a->rank, s->size = a->size;
  s->opt = a->opt;
  s->opt.all_levels = 0;
  s->ops = a->ops, s->nnodes = a->nnodes, s->why = a->why;
  const uint64_t n = bv_file_header(f)->nbricks;
  s->owner = malloc(sizeof *s->owner * (n ? n : 1));
  s->near = calloc((size_t)s->size, 1); /* nothing is lent in place: every brick is made */
  int rc = s->owner && s->near ? 0 : bv_diag_set(d, BV_ENOMEM, "out of memory");
  if (rc == 0) memcpy(s->owner, a->owner, sizeof *s->owner * n);
  if (rc == 0) rc = bv__store_setup_cache(s, bv_file_path(f), d);
  if (rc != 0) {
    bv__store_free(s);
    return rc;
  }
  *out = s;
  return 0;
}

int bv_store_open_blend(bv_store *a, bv_store *b, double w, bv_store **out, bv_diag *d) {
  *out = NULL;
  if (a->blend_a != NULL || b->blend_a != NULL || a->opt.level != b->opt.level ||
      strcmp(bv_file_path(bv_store_top(a)), bv_file_path(bv_store_top(b))) != 0 ||
      a->size != b->size)
    return bv_diag_set(d, BV_EINVAL, "%s: a blend needs two steps' stores of one file",
                       bv_file_path(a->f));
  bv_file *bf = NULL;
  int rc = bv_file_blend(a->base, b->base, w, &bf, d);
  if (rc != 0) return rc;
  const uint32_t l0 = a->opt.level;
  bv_store *s = NULL;
  rc = open_level(a, b, (float)w, bv_file_level(bf, l0), bf, &s, d);
  if (rc != 0) {
    bv_file_close(bf);
    return rc;
  }
  s->blend_file = bf;
  s->opt.all_levels = a->opt.all_levels;
  for (uint32_t l = 1; rc == 0 && l0 == 0 && l < BV_MAX_LEVELS; l++)
    if (a->sub[l] != NULL && b->sub[l] != NULL)
      rc = open_level(a->sub[l], b->sub[l], (float)w, bv_file_level(bf, l), bf, &s->sub[l], d);
  if (rc != 0) {
    bv_store_close(s);
    return rc;
  }
  s->blend_wd = w;
  *out = s;
  return 0;
}

double bv_store_time(const bv_store *s) {
  return s->blend_a ? s->blend_a->opt.step + s->blend_wd : (double)s->opt.step;
}
