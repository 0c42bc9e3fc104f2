/* bv_file.c - opening and validating brick files. */
#define _GNU_SOURCE
#include "bv_file.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "bv_codec.h"
#include "bv_format_internal.h"
#include "bv_io.h"

struct bv_file {
  int fd;
  int owns_fd;                       /* 0 for a level of detail: it shares its file's descriptor */
  uint32_t nlevels;                  /* level 0 only: levels of detail, 1 .. BV_MAX_LEVELS */
  struct bv_file *lv[BV_MAX_LEVELS]; /* level 0 only: lv[0] = the file itself */
  char *path;
  bv_header h;
  bv_brick_entry *entries;
  uint64_t *morton;
  bv_range *pyramid;
  uint64_t *level_start; /* node index of each pyramid level */
  size_t brick_bytes;
  uint64_t payload_end; /* where the last payload ends (data_offset without any) */
  /* Version 3. base: where the step's header lies (0 for step 0); section_end:
   * where its last level's section ends, page-aligned (the next step's header
   * or the step directory); first_data: steps after the first only, step 0's
   * data offset (a payload before the section's data offset is a reference
   * to an earlier one, at or after first_data); nsteps, step: step 0 only. */
  uint64_t base, section_end, first_data;
  uint32_t nsteps;
  struct bv_file **step;
  uint64_t *dir; /* step 0 only: each step's header offset */
};

const bv_header *bv_file_header(const bv_file *f) { return &f->h; }
const char *bv_file_path(const bv_file *f) { return f->path; }
int bv_file_fd(const bv_file *f) { return f->fd; }
const bv_brick_entry *bv_file_entry(const bv_file *f, uint64_t id) { return &f->entries[id]; }
const uint64_t *bv_file_morton_order(const bv_file *f) { return f->morton; }
size_t bv_file_brick_bytes(const bv_file *f) { return f->brick_bytes; }

void bv_file_brick_coords(const bv_file *f, uint64_t id, uint32_t c[3]) {
  c[0] = (uint32_t)(id % f->h.grid[0]);
  c[1] = (uint32_t)(id / f->h.grid[0] % f->h.grid[1]);
  c[2] = (uint32_t)(id / f->h.grid[0] / f->h.grid[1]);
}

const bv_range *bv_file_pyramid(const bv_file *f, uint32_t level, uint32_t dims[3]) {
  if (level >= f->h.pyramid_levels) return NULL;
  if (dims != NULL) bv_pyramid_dims(f->h.grid, level, dims);
  return f->pyramid + f->level_start[level];
}

uint64_t bv_file_payload_end(const bv_file *f) { return f->payload_end; }

uint32_t bv_file_levels(const bv_file *f) { return f->nlevels ? f->nlevels : 1; }

uint32_t bv_file_steps(const bv_file *f) { return f->nsteps ? f->nsteps : 1; }

const bv_file *bv_file_step(const bv_file *f, uint32_t t) {
  if (t == 0) return f;
  return t < f->nsteps ? f->step[t] : NULL;
}

void bv_file_series_header(const bv_file *f, uint32_t t, bv_header *out) {
  *out = bv_file_step(f, t)->h;
  const uint32_t T = bv_file_steps(f);
  if (T == 1) return;
  double lo = INFINITY, hi = -INFINITY;
  for (uint32_t s = 0; s < T; s++) { /* (a step of nothing but missing values has no range) */
    const bv_header *h = &bv_file_step(f, s)->h;
    if (h->missing == h->dims[0] * h->dims[1] * h->dims[2]) continue;
    lo = h->vmin < lo ? h->vmin : lo;
    hi = h->vmax > hi ? h->vmax : hi;
  }
  if (!(lo <= hi)) lo = hi = 0;
  out->vmin = lo, out->vmax = hi;
  memset(out->hist, 0, sizeof out->hist);
  for (uint32_t s = 0; s < T; s++) {
    const bv_header *h = &bv_file_step(f, s)->h;
    for (unsigned i = 0; i < BV_HIST_BINS; i++) {
      const double v = h->vmin + (h->vmax - h->vmin) * (i + 0.5) / BV_HIST_BINS;
      out->hist[bv_hist_bin(v, lo, hi)] += h->hist[i];
    }
  }
}

uint64_t bv_file_references(const bv_file *f) {
  uint64_t n = 0;
  for (uint64_t i = 0; f->first_data && i < f->h.nbricks; i++)
    if (!(f->entries[i].flags & BV_BRICK_NO_PAYLOAD) && f->entries[i].offset < f->h.data_offset)
      n++;
  return n;
}

const bv_file *bv_file_level(const bv_file *f, uint32_t l) {
  if (l == 0) return f;
  return l < f->nlevels ? f->lv[l] : NULL;
}

void bv_file_close(bv_file *f) {
  if (f == NULL) return;
  for (uint32_t l = 1; l < f->nlevels; l++) bv_file_close(f->lv[l]);
  for (uint32_t t = 1; f->step && t < f->nsteps; t++) bv_file_close(f->step[t]);
  free(f->step);
  free(f->dir);
  if (f->fd >= 0 && f->owns_fd) close(f->fd);
  free(f->path);
  free(f->entries);
  free(f->morton);
  free(f->pyramid);
  free(f->level_start);
  free(f);
}

/* Brick id of a time between two steps: a constant brick where both are
 * constant (EMPTY only if both are: the background), else a payload whose
 * range is the union of theirs, which holds every blend of their values. */
static bv_brick_entry blend_entry(const bv_brick_entry *a, const bv_brick_entry *b, float w,
                                  size_t bytes) {
  bv_brick_entry e;
  memset(&e, 0, sizeof e);
  e.raw_size = bytes;
  e.codec = BV_CODEC_NONE;
  e.flags = (a->flags | b->flags) &
            (BV_BRICK_PARTIAL_X | BV_BRICK_PARTIAL_Y | BV_BRICK_PARTIAL_Z | BV_BRICK_MISSING);
  if ((a->flags & BV_BRICK_NO_PAYLOAD) && (b->flags & BV_BRICK_NO_PAYLOAD)) {
    const float va = (float)a->value, vb = (float)b->value;
    e.value = (double)(va + w * (vb - va)); /* as bv_store blends a voxel */
    e.flags |= (a->flags & b->flags & BV_BRICK_EMPTY) ? BV_BRICK_EMPTY : BV_BRICK_HOMOGENEOUS;
    e.vmin = e.vmax = e.value;
    return e;
  }
  e.vmin = fmin(a->vmin, b->vmin); /* (fmin: a brick of missing values has a NaN range) */
  e.vmax = fmax(a->vmax, b->vmax);
  return e;
}

/* One level of the blend: a's geometry, f32 voxels, the tables combined. */
static int blend_level(const bv_file *a, const bv_file *b, float w, const char *suffix,
                       bv_file **out) {
  bv_file *g = calloc(1, sizeof *g);
  if (g == NULL) return BV_ENOMEM;
  *out = g;
  g->fd = -1;
  g->h = a->h;
  g->h.type = BV_TYPE_F32;
  g->h.codec = BV_CODEC_NONE;
  g->h.vmin = fmin(a->h.vmin, b->h.vmin);
  g->h.vmax = fmax(a->h.vmax, b->h.vmax);
  g->h.missing = a->h.missing > b->h.missing ? a->h.missing : b->h.missing;
  g->h.flags |= b->h.flags & BV_HDR_MISSING;
  const uint64_t e3 = (uint64_t)(a->h.brick + 2 * BV_GHOST);
  g->brick_bytes = (size_t)(e3 * e3 * e3 * sizeof(float));
  const uint64_t n = a->h.nbricks, nodes = bv_pyramid_nodes(a->h.grid);
  g->path = malloc(strlen(a->path) + strlen(suffix) + 1);
  g->entries = malloc(sizeof *g->entries * (n ? n : 1));
  g->morton = malloc(sizeof *g->morton * (n ? n : 1));
  g->pyramid = malloc(sizeof *g->pyramid * nodes);
  g->level_start = malloc(sizeof *g->level_start * a->h.pyramid_levels);
  if (!g->path || !g->entries || !g->morton || !g->pyramid || !g->level_start) return BV_ENOMEM;
  strcat(strcpy(g->path, a->path), suffix);
  memcpy(g->morton, a->morton, sizeof *g->morton * n);
  memcpy(g->level_start, a->level_start, sizeof *g->level_start * a->h.pyramid_levels);
  for (uint64_t i = 0; i < nodes; i++) {
    g->pyramid[i].vmin = fmin(a->pyramid[i].vmin, b->pyramid[i].vmin);
    g->pyramid[i].vmax = fmax(a->pyramid[i].vmax, b->pyramid[i].vmax);
  }
  for (uint64_t i = 0; i < n; i++)
    g->entries[i] = blend_entry(&a->entries[i], &b->entries[i], w, g->brick_bytes);
  return 0;
}

int bv_file_blend(const bv_file *a, const bv_file *b, double w, bv_file **out, bv_diag *d) {
  *out = NULL;
  if (a->h.nbricks != b->h.nbricks || a->h.brick != b->h.brick ||
      bv_file_levels(a) != bv_file_levels(b) || !(w > 0 && w < 1))
    return bv_diag_set(d, BV_EINVAL, "%s: cannot blend it with %s at %g: not two steps of one file",
                       a->path, b->path, w);
  char suffix[64];
  snprintf(suffix, sizeof suffix, " (blended %.6g of the way to the next step)", w);
  bv_file *g = NULL;
  int rc = blend_level(a, b, (float)w, suffix, &g);
  if (rc == 0) g->nlevels = bv_file_levels(a);
  for (uint32_t l = 1; rc == 0 && l < g->nlevels; l++) {
    char ls[96];
    snprintf(ls, sizeof ls, "%s (level %u)", suffix, l);
    rc = blend_level(bv_file_level(a, l), bv_file_level(b, l), (float)w, ls, &g->lv[l]);
  }
  if (rc != 0) {
    bv_file_close(g);
    return bv_diag_set(d, rc, "%s: out of memory for a blend of two steps", a->path);
  }
  g->lv[0] = g;
  *out = g;
  return 0;
}

static uint64_t align_up(uint64_t v, uint64_t a) { return (v + a - 1) / a * a; }

/* Checks the decoded header against itself and the file size. */
static int check_header(const bv_file *f, uint64_t fsize, bv_diag *d) {
  const bv_header *h = &f->h;
  const char *p = f->path;
  if (h->version < BV_FORMAT_VERSION || h->version > BV_FORMAT_VERSION_STEPS)
    return bv_diag_set(d, BV_EVERSION, "%s: format version %u, this build reads versions %u to %u",
                       p, h->version, BV_FORMAT_VERSION, BV_FORMAT_VERSION_STEPS);
  if (h->version == BV_FORMAT_VERSION_LEVELS && (h->levels < 2 || h->levels > BV_MAX_LEVELS))
    return bv_diag_set(d, BV_EFORMAT, "%s: %u levels of detail (a version 2 file has 2 .. %u)", p,
                       h->levels, BV_MAX_LEVELS);
  if (h->version == BV_FORMAT_VERSION_STEPS && (h->levels < 1 || h->levels > BV_MAX_LEVELS))
    return bv_diag_set(d, BV_EFORMAT, "%s: %u levels of detail (a version 3 file has 1 .. %u)", p,
                       h->levels, BV_MAX_LEVELS);
  if (h->version == BV_FORMAT_VERSION_STEPS && (h->steps < 2 || h->steps > BV_MAX_STEPS))
    return bv_diag_set(d, BV_EFORMAT, "%s: %u time steps (a version 3 file has 2 .. %u)", p,
                       h->steps, BV_MAX_STEPS);
  unsigned ts = bv_type_size(h->type);
  if (ts == 0) return bv_diag_set(d, BV_EFORMAT, "%s: unknown voxel type %d", p, (int)h->type);
  if (h->brick != 16 && h->brick != 32 && h->brick != 64 && h->brick != 128)
    return bv_diag_set(d, BV_EFORMAT, "%s: brick size %u is not 16, 32, 64 or 128", p, h->brick);
  if (h->ghost != BV_GHOST)
    return bv_diag_set(d, BV_EFORMAT, "%s: ghost width %u, expected %u", p, h->ghost, BV_GHOST);
  if (bv_codec_name(h->codec) == NULL)
    return bv_diag_set(d, BV_EFORMAT, "%s: unknown codec %d in header", p, (int)h->codec);
  if (h->page_align != BV_PAGE_ALIGN)
    return bv_diag_set(d, BV_EFORMAT, "%s: page alignment %u, expected %u", p, h->page_align,
                       BV_PAGE_ALIGN);
  uint64_t n = 1;
  for (int a = 0; a < 3; a++) {
    /* Morton codes hold 21 bits per axis; dims are capped so that every
     * product below fits in 64 bits. */
    if (h->dims[a] == 0 || h->dims[a] > ((uint64_t)1 << 40))
      return bv_diag_set(d, BV_EFORMAT, "%s: volume dimension %c = %llu out of range", p, "xyz"[a],
                         (unsigned long long)h -> dims[a]);
    uint64_t g = (h->dims[a] + h->brick - 1) / h->brick;
    if (g != h->grid[a] || g > ((uint64_t)1 << 21))
      return bv_diag_set(d, BV_EFORMAT, "%s: brick grid %c = %u does not match dims %llu / B %u", p,
                         "xyz"[a], h -> grid[a], (unsigned long long)h -> dims[a], h -> brick);
    n *= g; /* <= 2^63 by the cap above */
  }
  if (h->nbricks != n)
    return bv_diag_set(d, BV_EFORMAT, "%s: header says %llu bricks, grid has %llu", p,
                       (unsigned long long)h->nbricks, (unsigned long long)n);
  if (h->file_size != fsize)
    return bv_diag_set(d, fsize < h->file_size ? BV_ETRUNCATED : BV_EFORMAT,
                       "%s: file is %llu bytes, header says %llu%s", p, (unsigned long long)fsize,
                       (unsigned long long)h->file_size,
                       fsize < h->file_size ? " (truncated)" : "");
  if (h->table_offset != f->base + BV_HEADER_SIZE)
    return bv_diag_set(d, BV_EFORMAT, "%s: brick table at %llu, expected %llu", p,
                       (unsigned long long)h->table_offset,
                       (unsigned long long)(f->base + BV_HEADER_SIZE));
  /* n <= fsize / 64 keeps every size below in range before multiplying. */
  if (n > fsize / BV_ENTRY_SIZE || h->table_size != n * BV_ENTRY_SIZE)
    return bv_diag_set(d, BV_EFORMAT, "%s: brick table of %llu bytes for %llu bricks does not fit",
                       p, (unsigned long long)h->table_size, (unsigned long long)n);
  uint64_t nodes = bv_pyramid_nodes(h->grid);
  if (h->pyramid_levels != bv_pyramid_levels(h->grid) ||
      h->pyramid_offset != h->table_offset + h->table_size ||
      h->pyramid_size != nodes * BV_NODE_SIZE)
    return bv_diag_set(d, BV_EFORMAT, "%s: min/max pyramid layout is inconsistent", p);
  if (h->pyramid_offset > fsize || h->pyramid_size > fsize - h->pyramid_offset)
    return bv_diag_set(d, BV_ETRUNCATED, "%s: min/max pyramid extends past the end of the file", p);
  if (h->data_offset != align_up(h->pyramid_offset + h->pyramid_size, BV_PAGE_ALIGN))
    return bv_diag_set(d, BV_EFORMAT, "%s: payload area at %llu, expected page after pyramid", p,
                       (unsigned long long)h->data_offset);
  if (!(h->vmin <= h->vmax) || !isfinite(h->vmin) || !isfinite(h->vmax))
    return bv_diag_set(d, BV_EFORMAT, "%s: bad global value range", p);
  for (int a = 0; a < 3; a++)
    if (!(h->spacing[a] > 0) || !isfinite(h->spacing[a]) || !isfinite(h->origin[a]))
      return bv_diag_set(d, BV_EFORMAT, "%s: bad spacing or origin along %c", p, "xyz"[a]);
  if ((h->flags & BV_HDR_MISSING) && (h->type != BV_TYPE_F32 || h->missing == 0 ||
                                      h->missing > h->dims[0] * h->dims[1] * h->dims[2]))
    return bv_diag_set(d, BV_EFORMAT, "%s: the count of missing voxels is wrong", p);
  if ((h->flags & BV_HDR_DIRECTION) && (!bv_direction_valid(h->direction) || h->space > 2))
    return bv_diag_set(d, BV_EFORMAT, "%s: the direction matrix is not a rotation or reflection",
                       p);
  return 0;
}

static int check_entry(const bv_file *f, uint64_t id, const bv_brick_entry *e, bv_diag *d) {
  const bv_header *h = &f->h;
  const char *p = f->path;
  uint32_t c[3];
  bv_file_brick_coords(f, id, c);
  if (e->raw_size != f->brick_bytes)
    return bv_diag_set(d, BV_EFORMAT, "%s: brick %llu: raw size %llu, expected %zu", p,
                       (unsigned long long)id, (unsigned long long)e->raw_size, f->brick_bytes);
  uint32_t known = BV_BRICK_NO_PAYLOAD | BV_BRICK_PARTIAL_X | BV_BRICK_PARTIAL_Y |
                   BV_BRICK_PARTIAL_Z | BV_BRICK_MISSING;
  if ((e->flags & ~known) != 0 || (e->flags & BV_BRICK_NO_PAYLOAD) == BV_BRICK_NO_PAYLOAD ||
      ((e->flags & BV_BRICK_MISSING) && !(h->flags & BV_HDR_MISSING)) ||
      ((e->flags & BV_BRICK_MISSING) && (e->flags & BV_BRICK_HOMOGENEOUS)))
    return bv_diag_set(d, BV_EFORMAT, "%s: brick %llu: bad flags 0x%x", p, (unsigned long long)id,
                       e->flags);
  for (int a = 0; a < 3; a++) {
    int partial = (uint64_t)(c[a] + 1) * h->brick > h->dims[a];
    if (partial != !!(e->flags & (BV_BRICK_PARTIAL_X << a)))
      return bv_diag_set(d, BV_EFORMAT, "%s: brick %llu: partial flag along %c is wrong", p,
                         (unsigned long long)id, "xyz"[a]);
  }
  if ((e->flags & BV_BRICK_MISSING) && (e->flags & BV_BRICK_EMPTY)) { /* nothing but missing */
    if (e->offset != 0 || e->stored_size != 0 || !isnan(e->value) || !isnan(e->vmin) ||
        !isnan(e->vmax))
      return bv_diag_set(d, BV_EFORMAT, "%s: brick %llu: a missing brick with a payload or range",
                         p, (unsigned long long)id);
    return 0;
  }
  if (!(e->vmin <= e->vmax) || !isfinite(e->vmin) || !isfinite(e->vmax))
    return bv_diag_set(d, BV_EFORMAT, "%s: brick %llu: bad value range", p, (unsigned long long)id);
  if (e->flags & BV_BRICK_NO_PAYLOAD) {
    if (e->offset != 0 || e->stored_size != 0 || e->vmin != e->value || e->vmax != e->value)
      return bv_diag_set(d, BV_EFORMAT, "%s: brick %llu: constant brick with a payload or range", p,
                         (unsigned long long)id);
    return 0;
  }
  if (bv_codec_name((int)e->codec) == NULL)
    return bv_diag_set(d, BV_EFORMAT, "%s: brick %llu: unknown codec %u", p, (unsigned long long)id,
                       e->codec);
  if (!bv_codec_available((int)e->codec))
    return bv_diag_set(d, BV_ECODEC, "%s: brick %llu uses codec %s, which this build lacks", p,
                       (unsigned long long)id, bv_codec_name((int)e->codec));
  /* Before the data offset: a reference to an earlier step's payload (or
   * the step's finer level's), which must end before this section begins. */
  const int ref = e->offset < h->data_offset;
  const int bad_ref =
      ref && (f->first_data == 0 || e->offset < f->first_data || e->offset >= h->table_offset ||
              e->stored_size > h->table_offset - e->offset);
  if (e->offset % BV_PAGE_ALIGN != 0 || bad_ref)
    return bv_diag_set(d, BV_EFORMAT, "%s: brick %llu: payload offset %llu is misplaced", p,
                       (unsigned long long)id, (unsigned long long)e->offset);
  /* offset < file_size is checked first so the subtraction cannot wrap. */
  if (e->stored_size == 0 || e->offset >= h->file_size || e->stored_size > h->file_size - e->offset)
    return bv_diag_set(d, BV_EFORMAT,
                       "%s: brick %llu: payload [%llu, +%llu) points past the end "
                       "of the file (%llu bytes)",
                       p, (unsigned long long)id, (unsigned long long)e->offset,
                       (unsigned long long)e->stored_size, (unsigned long long)h->file_size);
  if (e->codec == BV_CODEC_NONE && e->stored_size != e->raw_size)
    return bv_diag_set(d, BV_EFORMAT, "%s: brick %llu: uncompressed payload of %llu bytes", p,
                       (unsigned long long)id, (unsigned long long)e->stored_size);
  if (e->stored_size > bv_codec_bound((int)e->codec, e->raw_size))
    return bv_diag_set(d, BV_EFORMAT, "%s: brick %llu: stored size %llu exceeds codec bound", p,
                       (unsigned long long)id, (unsigned long long)e->stored_size);
  return 0;
}

/* Reads and checks f's brick table and min/max pyramid (at the offsets of
 * f->h, already checked against the file's size): the table checksum, every
 * entry, the pyramid against the table and itself, payloads in Morton order
 * without overlap. *end: where the last payload ends (data_offset when
 * there is none). */
/* The brick table and the pyramid decoded from buf (as stored), each
 * entry checked, and the pyramid's level 0 against the bricks. */
static int decode_tables(bv_file *f, const unsigned char *buf, uint64_t nodes, bv_diag *d) {
  const bv_header *h = &f->h;
  for (uint64_t i = 0; i < h->nbricks; i++) {
    bv__entry_decode(buf + i * BV_ENTRY_SIZE, &f->entries[i]);
    int rc = check_entry(f, i, &f->entries[i], d);
    if (rc != 0) return rc;
  }
  const unsigned char *pb = buf + h->table_size;
  for (uint64_t i = 0; i < nodes; i++) {
    f->pyramid[i].vmin = bv_get_f64(pb + i * BV_NODE_SIZE);
    f->pyramid[i].vmax = bv_get_f64(pb + i * BV_NODE_SIZE + 8);
  }
  for (uint32_t l = 0, s = 0; l < h->pyramid_levels; l++) {
    uint32_t dd[3];
    bv_pyramid_dims(h->grid, l, dd);
    f->level_start[l] = s;
    s += dd[0] * dd[1] * dd[2];
  }
  /* (a brick of nothing but missing values has a NaN range, equal to itself here) */
#define SAME(a, b) ((a) == (b) || (isnan(a) && isnan(b)))
  for (uint64_t i = 0; i < h->nbricks; i++)
    if (!SAME(f->pyramid[i].vmin, f->entries[i].vmin) ||
        !SAME(f->pyramid[i].vmax, f->entries[i].vmax))
      return bv_diag_set(d, BV_EFORMAT, "%s: pyramid level 0 disagrees with brick %llu", f->path,
                         (unsigned long long)i);
#undef SAME
  return 0;
}

/* Every upper node is the min/max of its children, so skipping by the
 * pyramid never hides a visible brick. */
static int check_pyramid(const bv_file *f, bv_diag *d) {
  const bv_header *h = &f->h;
  for (uint32_t l = 1; l < h->pyramid_levels; l++) {
    uint32_t pd[3], cd[3];
    bv_pyramid_dims(h->grid, l, pd);
    bv_pyramid_dims(h->grid, l - 1, cd);
    const bv_range *par = f->pyramid + f->level_start[l], *ch = f->pyramid + f->level_start[l - 1];
    for (uint32_t z = 0; z < pd[2]; z++)
      for (uint32_t y = 0; y < pd[1]; y++)
        for (uint32_t x = 0; x < pd[0]; x++) {
          double lo = INFINITY, hi = -INFINITY;
          for (uint32_t k = 0; k < 8; k++) {
            uint32_t cx = 2 * x + (k & 1), cy = 2 * y + (k >> 1 & 1), cz = 2 * z + (k >> 2);
            if (cx >= cd[0] || cy >= cd[1] || cz >= cd[2]) continue;
            const bv_range *c = &ch[cx + (uint64_t)cd[0] * (cy + (uint64_t)cd[1] * cz)];
            lo = fmin(lo, c->vmin);
            hi = fmax(hi, c->vmax);
          }
          const bv_range *n = &par[x + (uint64_t)pd[0] * (y + (uint64_t)pd[1] * z)];
          if (n->vmin != lo || n->vmax != hi)
            return bv_diag_set(d, BV_EFORMAT,
                               "%s: pyramid level %u node (%u, %u, %u) disagrees with "
                               "the level below",
                               f->path, l, x, y, z);
        }
  }
  return 0;
}

/* Payloads must lie in Morton order without overlap; *end: the last one's. */
static int check_payloads(bv_file *f, uint64_t *end_out, bv_diag *d) {
  const bv_header *h = &f->h;
  f->morton = malloc(sizeof *f->morton * (h->nbricks ? h->nbricks : 1));
  if (f->morton == NULL || bv_morton_order(h->grid, f->morton) != 0)
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", f->path);
  uint64_t end = h->data_offset;
  for (uint64_t i = 0; i < h->nbricks; i++) {
    const bv_brick_entry *e = &f->entries[f->morton[i]];
    if ((e->flags & BV_BRICK_NO_PAYLOAD) || e->offset < h->data_offset) continue; /* references */
    if (e->offset < end)
      return bv_diag_set(d, BV_EFORMAT,
                         "%s: brick %llu: payload overlaps or is out of Morton order", f->path,
                         (unsigned long long)f->morton[i]);
    end = e->offset + e->stored_size;
  }
  *end_out = f->payload_end = end;
  return 0;
}

static int load_tables(bv_file *f, uint64_t *end_out, bv_diag *d) {
  const char *path = f->path;
  const bv_header *h = &f->h;
  uint64_t e3 = (uint64_t)(h->brick + 2 * BV_GHOST);
  f->brick_bytes = (size_t)(e3 * e3 * e3 * bv_type_size(h->type));
  /* Table and pyramid are contiguous; both fit in the file (checked). */
  size_t tbytes = (size_t)(h->table_size + h->pyramid_size);
  unsigned char *buf = malloc(tbytes);
  uint64_t nodes = bv_pyramid_nodes(h->grid);
  f->entries = malloc(sizeof *f->entries * h->nbricks);
  f->pyramid = malloc(sizeof *f->pyramid * nodes);
  f->level_start = malloc(sizeof *f->level_start * h->pyramid_levels);
  int rc = 0;
  if (buf == NULL || f->entries == NULL || f->pyramid == NULL || f->level_start == NULL)
    rc = bv_diag_set(d, BV_ENOMEM, "%s: out of memory for a table of %llu bricks", path,
                     (unsigned long long)h->nbricks);
  else if ((rc = bv_pread_full(f->fd, buf, tbytes, h->table_offset)) != 0)
    rc = bv_diag_set(d, rc, "%s: cannot read brick table", path);
  else if (bv__hash(buf, tbytes) != h->table_checksum)
    rc = bv_diag_set(d, BV_ECHECKSUM, "%s: brick table checksum mismatch (table damaged)", path);
  if (rc == 0) rc = decode_tables(f, buf, nodes, d);
  free(buf);
  if (rc == 0) rc = check_pyramid(f, d);
  if (rc == 0) rc = check_payloads(f, end_out, d);
  return rc;
}

/* Level l of f: its record checked against the level below (dims halved,
 * rounding up; its section starting on the first page after the level
 * below ends), then its tables, as a bv_file sharing f's descriptor whose
 * header is level 0's with the level's geometry: spacing 2^l times, origin
 * at the centre of its first voxel's 2^l children, value range its own.
 * *end: where the level below ends; on return, where this one ends. */
static int open_level(bv_file *f, uint32_t l, uint64_t fsize, uint64_t *end, bv_diag *d) {
  const bv_header *h0 = &f->h;
  const struct bv_level_rec *r = &h0->level[l];
  const bv_file *below = f->lv[l - 1];
  char name[64];
  snprintf(name, sizeof name, " (level %u)", l);
  bv_file *g = calloc(1, sizeof *g);
  if (g == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", f->path);
  f->lv[l] = g; /* closed with f */
  g->fd = f->fd;
  g->first_data = f->first_data;
  g->path = malloc(strlen(f->path) + sizeof name);
  if (g->path == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", f->path);
  strcpy(g->path, f->path);
  strcat(g->path, name);
  const char *p = g->path;
  uint64_t n = 1;
  for (int a = 0; a < 3; a++) {
    const uint64_t want = (below->h.dims[a] + 1) / 2, gw = (want + h0->brick - 1) / h0->brick;
    if (r->dims[a] != want || r->grid[a] != gw)
      return bv_diag_set(d, BV_EFORMAT,
                         "%s: dims %c = %llu, grid %u; the level below gives %llu, %llu", p,
                         "xyz"[a], (unsigned long long)r -> dims[a], r -> grid[a],
                         (unsigned long long)want, (unsigned long long)gw);
    n *= gw;
  }
  const uint64_t start = align_up(*end, BV_PAGE_ALIGN), nodes = bv_pyramid_nodes(r->grid);
  if (r->nbricks != n || r->table_offset != start || r->table_size != n * BV_ENTRY_SIZE ||
      r->pyramid_levels != bv_pyramid_levels(r->grid) ||
      r->pyramid_offset != r->table_offset + r->table_size ||
      r->pyramid_size != nodes * BV_NODE_SIZE ||
      r->data_offset != align_up(r->pyramid_offset + r->pyramid_size, BV_PAGE_ALIGN))
    return bv_diag_set(d, BV_EFORMAT,
                       "%s: level table layout is inconsistent (section at %llu, expected %llu)", p,
                       (unsigned long long)r->table_offset, (unsigned long long)start);
  if (r->data_offset > fsize || n > fsize / BV_ENTRY_SIZE)
    return bv_diag_set(d, BV_ETRUNCATED, "%s: the level's tables extend past the end of the file",
                       p);
  g->h = *h0;
  bv_header *h = &g->h;
  memcpy(h->dims, r->dims, sizeof h->dims);
  memcpy(h->grid, r->grid, sizeof h->grid);
  h->nbricks = r->nbricks;
  h->table_offset = r->table_offset;
  h->table_size = r->table_size;
  h->pyramid_offset = r->pyramid_offset;
  h->pyramid_size = r->pyramid_size;
  h->pyramid_levels = r->pyramid_levels;
  h->data_offset = r->data_offset;
  h->table_checksum = r->table_checksum;
  /* payloads end before the next level's section (or the file's end) */
  h->file_size = l + 1 < h0->levels ? h0->level[l + 1].table_offset : f->section_end;
  if (h->file_size > fsize || h->file_size < h->data_offset)
    return bv_diag_set(d, BV_EFORMAT, "%s: the next level's section starts inside this one", p);
  const double f2 = (double)(1u << l);
  for (int a = 0; a < 3; a++) {
    h->spacing[a] = h0->spacing[a] * f2;
    h->origin[a] = h0->origin[a] + 0.5 * (f2 - 1) * h0->spacing[a];
  }
  int rc = load_tables(g, end, d);
  if (rc != 0) return rc;
  const bv_range *top = g->pyramid + g->level_start[h->pyramid_levels - 1];
  h->vmin = top->vmin;
  h->vmax = top->vmax;
  if (!(h->vmin <= h->vmax)) h->vmin = h->vmax = 0; /* every voxel missing */
  if (l + 1 == h0->levels && h0->version < BV_FORMAT_VERSION_STEPS && h0->file_size != *end)
    return bv_diag_set(d, BV_EFORMAT, "%s: file is %llu bytes, its last level ends at %llu", p,
                       (unsigned long long)h0->file_size, (unsigned long long)*end);
  return 0;
}

static int read_steps(const bv_file *f, uint64_t fsize, uint64_t *dir, bv_diag *d);

/* Step 0 of a version 3 file: its directory read, so that step 0's section
 * ends where step 1's header begins. */
static int start_steps(bv_file *f, uint64_t fsize, bv_diag *d) {
  f->dir = malloc(sizeof *f->dir * f->h.steps);
  f->step = calloc(f->h.steps, sizeof *f->step);
  if (f->dir == NULL || f->step == NULL)
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory for %u steps", f->path, f->h.steps);
  f->nsteps = f->h.steps;
  f->step[0] = f;
  int rc = read_steps(f, fsize, f->dir, d);
  if (rc == 0) f->section_end = f->dir[1];
  return rc;
}

/* The section whose header is hb (at f->base, ending at f->section_end):
 * checked, its tables and levels loaded. */
static int open_section(bv_file *f, const unsigned char *hb, uint64_t fsize, bv_diag *d) {
  const char *path = f->path;
  if (bv_get_u64(hb + BV_H_CHECKSUM) != bv__hash(hb, BV_H_CHECKSUM))
    return bv_diag_set(d, BV_ECHECKSUM, "%s: header checksum mismatch (header damaged)", path);
  if (bv_get_u32(hb + BV_H_HEADER_SIZE) != BV_HEADER_SIZE)
    return bv_diag_set(d, BV_EFORMAT, "%s: header size %u, expected %u", path,
                       bv_get_u32(hb + BV_H_HEADER_SIZE), BV_HEADER_SIZE);
  bv__header_decode(hb, &f->h);
  int rc = check_header(f, fsize, d);
  if (rc == 0 && f->h.version == BV_FORMAT_VERSION_STEPS && f->base == 0)
    rc = start_steps(f, fsize, d);
  if (rc != 0) return rc;
  uint64_t end;
  if ((rc = load_tables(f, &end, d)) != 0) return rc;
  f->nlevels = f->h.levels;
  f->lv[0] = f;
  for (uint32_t l = 1; l < f->nlevels; l++)
    if ((rc = open_level(f, l, fsize, &end, d)) != 0) return rc;
  if (f->h.version == BV_FORMAT_VERSION_STEPS && align_up(end, BV_PAGE_ALIGN) != f->section_end)
    return bv_diag_set(d, BV_EFORMAT, "%s: the step ends at %llu, the next section begins at %llu",
                       path, (unsigned long long)end, (unsigned long long)f->section_end);
  return 0;
}

/* The step directory of a version 3 file (steps_offset: T header offsets,
 * then their XXH3-64), checked: step 0 at 0, each on a page, in order. */
static int read_steps(const bv_file *f, uint64_t fsize, uint64_t *dir, bv_diag *d) {
  const bv_header *h = &f->h;
  const uint64_t T = h->steps, off = h->steps_offset;
  if (off % BV_PAGE_ALIGN != 0 || off < BV_HEADER_SIZE || off > fsize || fsize - off != 8 * T + 8)
    return bv_diag_set(d, BV_EFORMAT, "%s: step directory at %llu does not end the file", f->path,
                       (unsigned long long)off);
  unsigned char *buf = malloc(8 * T + 8);
  if (buf == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", f->path);
  int rc = bv_pread_full(f->fd, buf, 8 * T + 8, off);
  if (rc != 0)
    rc = bv_diag_set(d, rc, "%s: cannot read the step directory", f->path);
  else if (bv__hash(buf, 8 * T) != bv_get_u64(buf + 8 * T))
    rc = bv_diag_set(d, BV_ECHECKSUM, "%s: step directory checksum mismatch", f->path);
  for (uint64_t t = 0; rc == 0 && t < T; t++) {
    dir[t] = bv_get_u64(buf + 8 * t);
    const int bad = t == 0 ? dir[0] != 0
                           : dir[t] % BV_PAGE_ALIGN != 0 || dir[t] <= dir[t - 1] ||
                                 dir[t] > off - BV_HEADER_SIZE;
    if (bad)
      rc = bv_diag_set(d, BV_EFORMAT, "%s: step %llu's header at %llu is misplaced", f->path,
                       (unsigned long long)t, (unsigned long long)dir[t]);
  }
  free(buf);
  return rc;
}

/* Step t (>= 1) of f at dir[t], a bv_file of its own sharing f's
 * descriptor, named "PATH (step t)": the same grid, type and frame as step
 * 0, payloads of its own or references to earlier ones. */
static int open_step(bv_file *f, uint32_t t, const uint64_t *dir, uint64_t fsize, bv_diag *d) {
  bv_file *g = calloc(1, sizeof *g);
  if (g == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", f->path);
  f->step[t] = g; /* closed with f */
  g->fd = f->fd;
  g->base = dir[t];
  g->section_end = t + 1 < f->nsteps ? dir[t + 1] : f->h.steps_offset;
  g->first_data = f->h.data_offset;
  char name[40];
  snprintf(name, sizeof name, " (step %u)", t);
  g->path = malloc(strlen(f->path) + sizeof name);
  if (g->path == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", f->path);
  strcpy(g->path, f->path);
  strcat(g->path, name);
  unsigned char hb[BV_HEADER_SIZE];
  int rc = bv_pread_full(f->fd, hb, BV_HEADER_SIZE, dir[t]);
  if (rc != 0) return bv_diag_set(d, rc, "%s: cannot read its header", g->path);
  if (memcmp(hb, BV_MAGIC, 8) != 0)
    return bv_diag_set(d, BV_EFORMAT, "%s: no header at %llu (bad magic)", g->path,
                       (unsigned long long)dir[t]);
  if ((rc = open_section(g, hb, fsize, d)) != 0) return rc;
  const bv_header *a = &f->h, *b = &g->h;
  if (b->version != a->version || b->steps != a->steps || b->steps_offset != a->steps_offset)
    return bv_diag_set(d, BV_EFORMAT, "%s: its header disagrees with step 0's on the steps",
                       g->path);
  if (memcmp(a->dims, b->dims, sizeof a->dims) || a->type != b->type || a->brick != b->brick ||
      memcmp(a->spacing, b->spacing, sizeof a->spacing) ||
      memcmp(a->origin, b->origin, sizeof a->origin) ||
      (a->flags & ~BV_HDR_MISSING) != (b->flags & ~BV_HDR_MISSING) ||
      memcmp(a->direction, b->direction, sizeof a->direction))
    return bv_diag_set(d, BV_EFORMAT, "%s: its grid, type or frame differs from step 0's", g->path);
  return 0;
}

/* Steps 1 .. T - 1 of a version 3 file whose step 0 is open. */
static int open_steps(bv_file *f, uint64_t fsize, bv_diag *d) {
  int rc = 0;
  for (uint32_t t = 1; rc == 0 && t < f->nsteps; t++) rc = open_step(f, t, f->dir, fsize, d);
  return rc;
}

int bv_file_open(const char *path, bv_file **out, bv_diag *d) {
  *out = NULL;
  bv_file *f = calloc(1, sizeof *f);
  if (f == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", path);
  f->fd = -1;
  int rc = 0;
  f->path = strdup(path);
  if (f->path == NULL) {
    rc = bv_diag_set(d, BV_ENOMEM, "%s: out of memory", path);
    goto fail;
  }
  f->fd = open(path, O_RDONLY | O_CLOEXEC);
  if (f->fd < 0) {
    rc = bv_diag_set(d, BV_EIO, "%s: cannot open: %s", path, strerror(errno));
    goto fail;
  }
  struct stat st;
  if (fstat(f->fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    rc = bv_diag_set(d, BV_EIO, "%s: not a regular file", path);
    goto fail;
  }
  uint64_t fsize = (uint64_t)st.st_size;
  unsigned char hb[BV_HEADER_SIZE];
  if (fsize < BV_HEADER_SIZE) {
    rc = bv_diag_set(
        d,
        fsize >= 8 && bv_pread_full(f->fd, hb, 8, 0) == 0 && memcmp(hb, BV_MAGIC, 8) == 0
            ? BV_ETRUNCATED
            : BV_EFORMAT,
        "%s: %llu bytes is shorter than the %u-byte header: not a brick file or "
        "truncated",
        path, (unsigned long long)fsize, BV_HEADER_SIZE);
    goto fail;
  }
  if ((rc = bv_pread_full(f->fd, hb, BV_HEADER_SIZE, 0)) != 0) {
    rc = bv_diag_set(d, rc, "%s: cannot read header", path);
    goto fail;
  }
  if (memcmp(hb, BV_MAGIC, 8) != 0) {
    rc = bv_diag_set(d, BV_EFORMAT, "%s: not a brick file (bad magic)", path);
    goto fail;
  }
  f->owns_fd = 1;
  f->section_end = fsize;
  if ((rc = open_section(f, hb, fsize, d)) == 0 && f->h.version == BV_FORMAT_VERSION_STEPS)
    rc = open_steps(f, fsize, d);
  if (rc != 0) goto fail;
  *out = f;
  return 0;
fail:
  bv_file_close(f);
  return rc;
}

void bv_file_fill_constant(const bv_file *f, uint64_t id, void *dst) {
  double v = f->entries[id].value;
  size_t n = f->brick_bytes / bv_type_size(f->h.type);
  switch (f->h.type) {
  case BV_TYPE_U8: memset(dst, (int)(uint8_t)v, n); break;
  case BV_TYPE_U16:
    for (size_t i = 0; i < n; i++) ((uint16_t *)dst)[i] = (uint16_t)v;
    break;
  case BV_TYPE_I16:
    for (size_t i = 0; i < n; i++) ((int16_t *)dst)[i] = (int16_t)v;
    break;
  default:
    for (size_t i = 0; i < n; i++) ((float *)dst)[i] = (float)v;
    break;
  }
}

int bv_file_decode_payload(const bv_file *f, uint64_t id, const void *src, void *dst, int verify,
                           bv_diag *d) {
  const bv_brick_entry *e = &f->entries[id];
  if (e->flags & BV_BRICK_NO_PAYLOAD) {
    bv_file_fill_constant(f, id, dst);
    return 0;
  }
  int rc = bv_codec_decompress((int)e->codec, src, (size_t)e->stored_size, dst, f->brick_bytes);
  if (rc != 0)
    return bv_diag_set(d, rc, "%s: brick %llu: %s payload does not decode (%llu bytes at %llu)",
                       f->path, (unsigned long long)id, bv_codec_name((int)e->codec),
                       (unsigned long long)e->stored_size, (unsigned long long)e->offset);
  if (verify && bv__hash_check(dst, f->brick_bytes) != e->checksum)
    return bv_diag_set(d, BV_ECHECKSUM,
                       "%s: brick %llu: checksum mismatch (payload at byte %llu "
                       "damaged)",
                       f->path, (unsigned long long)id, (unsigned long long)e->offset);
  return 0;
}

int bv_file_read_brick(const bv_file *f, uint64_t id, void *dst, void *scratch, int verify,
                       bv_diag *d) {
  const bv_brick_entry *e = &f->entries[id];
  if (e->flags & BV_BRICK_NO_PAYLOAD) {
    bv_file_fill_constant(f, id, dst);
    return 0;
  }
  int rc;
  if (e->codec == BV_CODEC_NONE) {
    if ((rc = bv_pread_full(f->fd, dst, (size_t)e->stored_size, e->offset)) != 0)
      return bv_diag_set(d, rc, "%s: brick %llu: cannot read payload", f->path,
                         (unsigned long long)id);
    if (verify && bv__hash_check(dst, f->brick_bytes) != e->checksum)
      return bv_diag_set(d, BV_ECHECKSUM,
                         "%s: brick %llu: checksum mismatch (payload at byte "
                         "%llu damaged)",
                         f->path, (unsigned long long)id, (unsigned long long)e->offset);
    return 0;
  }
  void *tmp = scratch;
  if (tmp == NULL && (tmp = malloc((size_t)e->stored_size)) == NULL)
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", f->path);
  rc = bv_pread_full(f->fd, tmp, (size_t)e->stored_size, e->offset);
  if (rc != 0)
    rc = bv_diag_set(d, rc, "%s: brick %llu: cannot read payload", f->path, (unsigned long long)id);
  else
    rc = bv_file_decode_payload(f, id, tmp, dst, verify, d);
  if (tmp != scratch) free(tmp);
  return rc;
}

static int verify_level(const bv_file *f, bv_diag *d);

int bv_file_verify(const bv_file *f, bv_diag *d) {
  int rc = 0;
  for (uint32_t t = 0; rc == 0 && t < bv_file_steps(f); t++) {
    const bv_file *g = bv_file_step(f, t);
    rc = verify_level(g, d);
    for (uint32_t l = 1; rc == 0 && l < g->nlevels; l++) rc = verify_level(g->lv[l], d);
  }
  return rc;
}

static int verify_level(const bv_file *f, bv_diag *d) {
  void *dst = malloc(f->brick_bytes);
  void *scratch = malloc(bv_codec_bound(BV_CODEC_ZSTD, f->brick_bytes) +
                         bv_codec_bound(BV_CODEC_BLOSC_ZSTD, f->brick_bytes));
  int rc = 0;
  if (dst == NULL || scratch == NULL) {
    rc = bv_diag_set(d, BV_ENOMEM, "%s: out of memory", f->path);
  } else {
    for (uint64_t k = 0; k < f->h.nbricks && rc == 0; k++)
      rc = bv_file_read_brick(f, f->morton[k], dst, scratch, 1, d);
  }
  free(dst);
  free(scratch);
  return rc;
}

int bv_file_extract(const bv_file *f, const char *out, bv_diag *d) {
  const bv_header *h = &f->h;
  const unsigned ts = bv_type_size(h->type);
  const uint64_t nx = h->dims[0], ny = h->dims[1], nz = h->dims[2], B = h->brick, E = B + 4;
  size_t slice = (size_t)(nx * ny * ts);
  unsigned char *slab = malloc(slice * B);
  unsigned char *brick = malloc(f->brick_bytes);
  void *scratch = malloc(bv_codec_bound(BV_CODEC_ZSTD, f->brick_bytes) + 64);
  bv_outfile of = {.fd = -1};
  int rc = 0;
  if (slab == NULL || brick == NULL || scratch == NULL) {
    rc = bv_diag_set(d, BV_ENOMEM, "%s: out of memory for a slab of %u slices", out, h->brick);
    goto done;
  }
  if ((rc = bv_outfile_open(&of, out, d)) != 0) goto done;
  for (uint32_t bz = 0; bz < h->grid[2] && rc == 0; bz++) {
    uint64_t vz = nz - bz * B < B ? nz - bz * B : B;
    for (uint32_t by = 0; by < h->grid[1] && rc == 0; by++)
      for (uint32_t bx = 0; bx < h->grid[0] && rc == 0; bx++) {
        uint64_t id = bx + (uint64_t)h->grid[0] * (by + (uint64_t)h->grid[1] * bz);
        if ((rc = bv_file_read_brick(f, id, brick, scratch, 1, d)) != 0) break;
        uint64_t vx = nx - bx * B < B ? nx - bx * B : B, vy = ny - by * B < B ? ny - by * B : B;
        for (uint64_t k = 0; k < vz; k++)
          for (uint64_t j = 0; j < vy; j++)
            memcpy(slab + ((k * ny + by * B + j) * nx + bx * B) * ts,
                   brick + (((k + 2) * E + j + 2) * E + 2) * ts, vx * ts);
      }
    if (rc != 0) break;
    if (bv_host_big_endian()) bv_swap_bytes(slab, slice * vz / ts, ts);
    if (bv_pwrite_full(of.fd, slab, slice * vz, (uint64_t)bz * B * slice) != 0)
      rc = bv_diag_set(d, BV_EIO, "%s: write failed: %s", out, strerror(errno));
  }
  if (rc == 0) rc = bv_outfile_commit(&of, d);
done:
  if (rc != 0) bv_outfile_abort(&of);
  free(slab);
  free(brick);
  free(scratch);
  return rc;
}
