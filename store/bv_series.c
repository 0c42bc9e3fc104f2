/* bv_series.c - the stores of a series played in time (bv_series.h). */
#include "bv_series.h"

#include <math.h>
#include <stdlib.h>

#include "bv_par.h"

/* Bricks fetched into a store ahead, per level, reserved until its frame. */
typedef struct ahead_ids {
  uint64_t *ids[BV_MAX_LEVELS];
  size_t n[BV_MAX_LEVELS];
} ahead_ids;

struct bv_series {
  bv_store *base;  /* borrowed */
  bv_store *cur;   /* the current step's: base or own */
  bv_store *own;   /* cur when it is not base */
  bv_store *pair;  /* the later step of a blend */
  bv_store *ahead; /* a step opened ahead */
  bv_store *blend; /* between cur and pair, at time blend_t */
  double blend_t;
  int keep;
  ahead_ids fetched; /* into ahead */
  ahead_ids used;    /* into cur, when it was the one ahead */
};

static void ids_free(ahead_ids *a) {
  for (uint32_t l = 0; l < BV_MAX_LEVELS; l++) {
    free(a->ids[l]);
    a->ids[l] = NULL;
    a->n[l] = 0;
  }
}

int bv_series_open(bv_store *base, int keep, bv_series **out, bv_diag *d) {
  *out = calloc(1, sizeof **out);
  int rc = *out ? 0 : bv_diag_set(d, BV_ENOMEM, "out of memory");
  if ((rc = bv_mpi_agree(bv_store_comm(base), rc, d)) != 0) {
    free(*out);
    *out = NULL;
    return rc;
  }
  (*out)->base = (*out)->cur = base;
  (*out)->keep = keep;
  return 0;
}

static void close_ahead(bv_series *p) {
  bv_store_close(p->ahead);
  p->ahead = NULL;
  ids_free(&p->fetched);
}

void bv_series_close(bv_series *p) {
  if (p == NULL) return;
  bv_series_done(p);
  bv_store_close(p->blend); /* local */
  close_ahead(p);
  bv_store_close(p->pair);
  bv_store_close(p->own);
  free(p);
}

bv_store *bv_series_store(const bv_series *p) { return p->cur; }

/* cur becomes step want's store. */
static int move_to(bv_series *p, uint32_t want, bv_diag *d) {
  bv_store *next = p->base;
  int rc = 0;
  if (p->ahead && bv_store_step(p->ahead) == want) {
    next = p->ahead;
    p->ahead = NULL;
    ids_free(&p->used);
    p->used = p->fetched; /* unreserved after the frame that uses them */
    p->fetched = (ahead_ids){{NULL}, {0}};
  } else if (p->pair && bv_store_step(p->pair) == want) {
    next = p->pair;
    p->pair = NULL;
  } else if (want != bv_store_step(p->base)) {
    rc = bv_store_open_step(p->base, want, &next, d); /* agreed inside */
  }
  if (rc != 0) return rc;
  if (p->ahead != NULL) close_ahead(p);      /* a guess that did not come */
  if (p->keep) bv_store_adopt(next, p->cur); /* unchanged bricks stay */
  bv_store_close(p->own);
  p->own = next == p->base ? NULL : next;
  p->cur = next;
  return 0;
}

int bv_series_seek(bv_series *p, double t, bv_store **render, bv_diag *d) {
  if (p->blend && p->blend_t == t) { /* its bricks made already stay */
    *render = p->blend;
    return 0;
  }
  bv_store_close(p->blend); /* local */
  p->blend = NULL;
  *render = p->cur;
  const uint32_t want = (uint32_t)floor(t);
  int rc = want == bv_store_step(p->cur) ? 0 : move_to(p, want, d);
  if (rc != 0 || t == (double)want) {
    *render = p->cur;
    return rc;
  }
  if (p->pair == NULL || bv_store_step(p->pair) != want + 1) {
    bv_store_close(p->pair);
    p->pair = NULL;
    if ((rc = bv_store_open_step(p->base, want + 1, &p->pair, d)) != 0) return rc;
    if (p->keep) bv_store_adopt(p->pair, p->cur);
  }
  rc = bv_store_open_blend(p->cur, p->pair, t - want, &p->blend, d);
  if ((rc = bv_mpi_agree(bv_store_comm(p->base), rc, d)) != 0) {
    bv_store_close(p->blend);
    p->blend = NULL;
    return rc;
  }
  p->blend_t = t;
  *render = p->blend;
  return 0;
}

int bv_series_ahead(bv_series *p, uint32_t step, bv_diag *d) {
  if (!p->keep || step == bv_store_step(p->cur) || step == bv_store_step(p->base) ||
      (p->pair && step == bv_store_step(p->pair)) ||
      (p->ahead && step == bv_store_step(p->ahead)) || step >= bv_file_steps(bv_store_top(p->base)))
    return 0;
  close_ahead(p);
  int rc = bv_store_open_step(p->base, step, &p->ahead, d);
  for (uint32_t l = 0; rc == 0 && l < BV_MAX_LEVELS; l++) {
    bv_store *a = bv_store_at_level(p->ahead, l), *c = bv_store_at_level(p->cur, l);
    if (a != NULL && c != NULL)
      bv_store_prefetch_changed(a, c, &p->fetched.ids[l], &p->fetched.n[l]);
  }
  return rc; /* agreed inside the open */
}

void bv_series_done(bv_series *p) {
  if (p == NULL) return;
  for (uint32_t l = 0; l < BV_MAX_LEVELS; l++) {
    bv_store *c = bv_store_at_level(p->cur, l);
    if (c != NULL && p->used.n[l]) bv_store_unreserve(c, p->used.ids[l], p->used.n[l]);
  }
  ids_free(&p->used);
}
