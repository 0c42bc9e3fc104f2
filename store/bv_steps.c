/* bv_steps.c - time steps joined into one version 3 brick file, a payload
 * equal to one stored earlier kept once (store/FORMAT.md, "Time steps"). */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bv_file.h"
#include "bv_format_internal.h"
#include "bv_io.h"
#include "bv_writer.h"

/* A stored payload, found again by the checksum of its decoded bytes. */
typedef struct stored {
  uint64_t checksum, size, offset;
  uint32_t codec, used;
} stored;

struct bv_steps {
  char out[4096], target[4200], scratch[4200];
  int slot_target, slot_scratch, fd, dedup;
  uint32_t steps, cap_steps;
  bv_header *hdr; /* each step's header as it will be written */
  uint64_t *dir;  /* each step's header offset */
  uint64_t end;   /* where the joined file's content ends */
  stored *tab;    /* open addressing, power-of-two size */
  uint64_t tab_cap, tab_n;
  stored *pending; /* the section being written: findable once it is done */
  uint64_t npending, cap_pending;
  bv_steps_stats st;
  unsigned char *a, *b; /* two payload buffers */
  size_t ab_cap;
};

static uint64_t align_up(uint64_t v, uint64_t a) { return (v + a - 1) / a * a; }

static int tab_grow(bv_steps *w) {
  const uint64_t cap = w->tab_cap ? 2 * w->tab_cap : 1024;
  stored *t = calloc(cap, sizeof *t);
  if (t == NULL) return BV_ENOMEM;
  for (uint64_t i = 0; i < w->tab_cap; i++) {
    if (!w->tab[i].used) continue;
    uint64_t k = w->tab[i].checksum & (cap - 1);
    while (t[k].used) k = (k + 1) & (cap - 1);
    t[k] = w->tab[i];
  }
  free(w->tab);
  w->tab = t;
  w->tab_cap = cap;
  return 0;
}

static int tab_put(bv_steps *w, const stored *s) {
  if (2 * (w->tab_n + 1) > w->tab_cap && tab_grow(w) != 0) return BV_ENOMEM;
  uint64_t k = s->checksum & (w->tab_cap - 1);
  while (w->tab[k].used) k = (k + 1) & (w->tab_cap - 1);
  w->tab[k] = *s;
  w->tab[k].used = 1;
  w->tab_n++;
  return 0;
}

static int buffers(bv_steps *w, size_t n) {
  if (n <= w->ab_cap) return 0;
  free(w->a);
  free(w->b);
  w->a = malloc(n);
  w->b = malloc(n);
  w->ab_cap = w->a && w->b ? n : 0;
  return w->ab_cap ? 0 : BV_ENOMEM;
}

/* An earlier payload equal byte for byte to the n bytes in w->a (with the
 * same checksum and codec): its offset, or 0. */
static int find_equal(bv_steps *w, const bv_brick_entry *e, uint64_t *at) {
  *at = 0;
  for (uint64_t k = e->checksum & (w->tab_cap - 1); w->tab_cap && w->tab[k].used;
       k = (k + 1) & (w->tab_cap - 1)) {
    const stored *s = &w->tab[k];
    if (s->checksum != e->checksum || s->size != e->stored_size || s->codec != e->codec) continue;
    if (bv_pread_full(w->fd, w->b, (size_t)s->size, s->offset) != 0) return BV_EIO;
    if (memcmp(w->a, w->b, (size_t)s->size) == 0) {
      *at = s->offset;
      return 0;
    }
  }
  return 0;
}

static int pending_add(bv_steps *w, const bv_brick_entry *e) {
  if (w->npending == w->cap_pending) {
    const uint64_t cap = w->cap_pending ? 2 * w->cap_pending : 256;
    stored *p = realloc(w->pending, cap * sizeof *p);
    if (p == NULL) return BV_ENOMEM;
    w->pending = p;
    w->cap_pending = cap;
  }
  w->pending[w->npending++] = (stored){e->checksum, e->stored_size, e->offset, e->codec, 1};
  return 0;
}

/* The section's payloads become findable by later sections. */
static int pending_flush(bv_steps *w) {
  for (uint64_t i = 0; i < w->npending; i++)
    if (w->dedup && tab_put(w, &w->pending[i]) != 0) return BV_ENOMEM;
  w->npending = 0;
  return 0;
}

/* One payload of the step's file lf: a reference to an equal earlier one,
 * or copied to *cursor (which moves past it). */
static int place_payload(bv_steps *w, const bv_file *lf, bv_brick_entry *e, uint64_t *cursor,
                         uint64_t *own_end) {
  if (buffers(w, (size_t)e->stored_size) != 0) return BV_ENOMEM;
  if (bv_pread_full(bv_file_fd(lf), w->a, (size_t)e->stored_size, e->offset) != 0) return BV_EIO;
  uint64_t at = 0;
  if (w->dedup && find_equal(w, e, &at) != 0) return BV_EIO;
  if (at != 0) {
    e->offset = at;
    w->st.referenced++;
    w->st.saved_bytes += e->stored_size;
    return 0;
  }
  if (bv_pwrite_full(w->fd, w->a, (size_t)e->stored_size, *cursor) != 0) return BV_EIO;
  e->offset = *cursor;
  *own_end = *cursor + e->stored_size;
  *cursor = align_up(*own_end, BV_PAGE_ALIGN);
  w->st.stored++;
  return pending_add(w, e);
}

/* Level lf of a step appended with its tables at table: entries, pyramid,
 * payloads (own or referenced); *end: where its last own payload ends. */
static int append_section(bv_steps *w, const bv_file *lf, uint64_t table, uint64_t *data,
                          uint64_t *checksum, uint64_t *end) {
  const bv_header *h = bv_file_header(lf);
  const size_t tb = (size_t)(h->table_size + h->pyramid_size);
  unsigned char *buf = malloc(tb);
  if (buf == NULL) return BV_ENOMEM;
  int rc = bv_pread_full(bv_file_fd(lf), buf, tb, h->table_offset) != 0 ? BV_EIO : 0;
  *data = align_up(table + tb, BV_PAGE_ALIGN);
  uint64_t cursor = *data;
  *end = *data;
  const uint64_t *order = bv_file_morton_order(lf);
  for (uint64_t k = 0; rc == 0 && k < h->nbricks; k++) {
    bv_brick_entry e = *bv_file_entry(lf, order[k]);
    if (!(e.flags & BV_BRICK_NO_PAYLOAD)) rc = place_payload(w, lf, &e, &cursor, end);
    bv__entry_encode(&e, buf + order[k] * BV_ENTRY_SIZE);
  }
  if (rc == 0) {
    *checksum = bv__hash(buf, tb);
    if (bv_pwrite_full(w->fd, buf, tb, table) != 0) rc = BV_EIO;
  }
  free(buf);
  return rc == 0 ? pending_flush(w) : rc;
}

int bv_steps_begin(const char *out_path, int dedup, bv_steps **out, bv_diag *d) {
  *out = NULL;
  bv_steps *w = calloc(1, sizeof *w);
  if (w == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", out_path);
  snprintf(w->out, sizeof w->out, "%s", out_path);
  snprintf(w->target, sizeof w->target, "%s.tmp.%d.steps", out_path, (int)getpid());
  snprintf(w->scratch, sizeof w->scratch, "%s.tmp.%d.step", out_path, (int)getpid());
  w->slot_target = bv_tmp_register(w->target);
  w->slot_scratch = bv_tmp_register(w->scratch);
  w->fd = -1;
  w->dedup = dedup;
  *out = w;
  return 0;
}

const char *bv_steps_next_path(const bv_steps *w) { return w->steps == 0 ? w->target : w->scratch; }

/* Step 0: the file built at the target, its payloads findable. */
static int first_step(bv_steps *w, bv_file *f, bv_diag *d) {
  w->fd = open(w->target, O_RDWR | O_CLOEXEC);
  if (w->fd < 0) return bv_diag_set(d, BV_EIO, "%s: cannot reopen: %s", w->out, strerror(errno));
  for (uint32_t l = 0; l < bv_file_levels(f); l++) {
    const bv_file *lf = bv_file_level(f, l);
    for (uint64_t i = 0; i < bv_file_header(lf)->nbricks; i++) {
      const bv_brick_entry *e = bv_file_entry(lf, i);
      if (e->flags & BV_BRICK_NO_PAYLOAD) continue;
      w->st.stored++;
      if (pending_add(w, e) != 0) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", w->out);
    }
    if (l + 1 == bv_file_levels(f)) w->end = bv_file_payload_end(lf);
  }
  if (pending_flush(w) != 0) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", w->out);
  w->hdr[0] = *bv_file_header(f);
  w->dir[0] = 0;
  return 0;
}

/* Step t >= 1: its header's place, then each level's section. */
static int later_step(bv_steps *w, const bv_file *f, bv_diag *d) {
  const bv_header *a = &w->hdr[0], *b = bv_file_header(f);
  if (memcmp(a->dims, b->dims, sizeof a->dims) || a->type != b->type || a->brick != b->brick ||
      bv_file_levels(f) != a->levels)
    return bv_diag_set(d, BV_EINVAL, "%s: step %u's grid, type or levels differ from step 0's",
                       w->out, w->steps);
  const uint64_t base = align_up(w->end, BV_PAGE_ALIGN);
  bv_header h = *b;
  uint64_t table = base + BV_HEADER_SIZE, end = 0;
  for (uint32_t l = 0; l < bv_file_levels(f); l++) {
    const bv_file *lf = bv_file_level(f, l);
    uint64_t data, sum;
    int rc = append_section(w, lf, table, &data, &sum, &end);
    if (rc != 0)
      return bv_diag_set(d, rc, "%s: cannot join step %u: %s", w->out, w->steps,
                         rc == BV_ENOMEM ? "out of memory" : strerror(errno));
    const bv_header *lh = bv_file_header(lf);
    if (l == 0) {
      h.table_offset = table, h.pyramid_offset = table + lh->table_size;
      h.data_offset = data, h.table_checksum = sum;
    } else {
      h.level[l].table_offset = table, h.level[l].pyramid_offset = table + lh->table_size;
      h.level[l].data_offset = data, h.level[l].table_checksum = sum;
    }
    table = align_up(end, BV_PAGE_ALIGN);
  }
  w->dir[w->steps] = base;
  w->hdr[w->steps] = h;
  w->end = end;
  return 0;
}

int bv_steps_add(bv_steps *w, bv_diag *d) {
  if (w->steps == w->cap_steps) {
    const uint32_t cap = w->cap_steps ? 2 * w->cap_steps : 16;
    bv_header *h = realloc(w->hdr, cap * sizeof *h);
    if (h != NULL) w->hdr = h;
    uint64_t *o = realloc(w->dir, cap * sizeof *o);
    if (o != NULL) w->dir = o;
    if (h == NULL || o == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", w->out);
    w->cap_steps = cap;
  }
  if (w->steps >= BV_MAX_STEPS)
    return bv_diag_set(d, BV_EINVAL, "%s: more than %u time steps", w->out, BV_MAX_STEPS);
  bv_file *f;
  int rc = bv_file_open(bv_steps_next_path(w), &f, d);
  if (rc != 0) return rc;
  rc = w->steps == 0 ? first_step(w, f, d) : later_step(w, f, d);
  bv_file_close(f);
  if (w->steps > 0) unlink(w->scratch);
  if (rc == 0) w->steps++;
  return rc;
}

/* The directory and every step's header (version 3) written. */
static int write_steps(bv_steps *w, bv_diag *d) {
  const uint64_t T = w->steps, off = align_up(w->end, BV_PAGE_ALIGN), size = off + 8 * T + 8;
  unsigned char *buf = malloc(8 * T + 8);
  if (buf == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", w->out);
  for (uint64_t t = 0; t < T; t++) bv_put_u64(buf + 8 * t, w->dir[t]);
  bv_put_u64(buf + 8 * T, bv__hash(buf, 8 * T));
  int rc = bv_pwrite_full(w->fd, buf, 8 * T + 8, off) != 0 ? BV_EIO : 0;
  free(buf);
  unsigned char hb[BV_HEADER_SIZE];
  for (uint64_t t = 0; rc == 0 && t < T; t++) {
    bv_header h = w->hdr[t];
    h.version = BV_FORMAT_VERSION_STEPS;
    h.steps = (uint32_t)T;
    h.steps_offset = off;
    h.file_size = size;
    bv__header_encode(&h, hb);
    if (bv_pwrite_full(w->fd, hb, BV_HEADER_SIZE, w->dir[t]) != 0) rc = BV_EIO;
  }
  if (rc == 0 && (ftruncate(w->fd, (off_t)size) != 0 || fsync(w->fd) != 0)) rc = BV_EIO;
  w->st.file_bytes = size;
  return rc ? bv_diag_set(d, rc, "%s: cannot write: %s", w->out, strerror(errno)) : 0;
}

int bv_steps_finish(bv_steps *w, bv_steps_stats *st, bv_diag *d) {
  int rc = w->steps == 0 ? bv_diag_set(d, BV_EINVAL, "%s: no time steps", w->out) : 0;
  if (rc == 0 && w->steps > 1) rc = write_steps(w, d);
  if (rc == 0 && w->steps == 1) w->st.file_bytes = w->end;
  if (w->fd >= 0) close(w->fd);
  w->fd = -1;
  if (rc == 0 && rename(w->target, w->out) != 0)
    rc = bv_diag_set(d, BV_EIO, "%s: cannot rename into place: %s", w->out, strerror(errno));
  w->st.steps = w->steps;
  if (rc == 0 && st) *st = w->st;
  bv_steps_abort(w);
  return rc;
}

void bv_steps_abort(bv_steps *w) {
  if (w == NULL) return;
  if (w->fd >= 0) close(w->fd);
  unlink(w->target); /* gone already after a rename */
  unlink(w->scratch);
  bv_tmp_release(w->slot_target);
  bv_tmp_release(w->slot_scratch);
  free(w->hdr);
  free(w->dir);
  free(w->tab);
  free(w->pending);
  free(w->a);
  free(w->b);
  free(w);
}
