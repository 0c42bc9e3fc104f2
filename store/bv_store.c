/* bv_store.c - ownership, mapping and the brick cache of the distributed store. */
#define _GNU_SOURCE
#include "bv_store.h"

#include <cjson/cJSON.h>
#include <errno.h>
#include <stdio.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

#include "bv_format_internal.h"
#include "bv_store_internal.h"

#define BV_MAP_ALIGN (2u << 20) /* a huge page of x86-64 and arm64 (4 KiB base pages) */

const bv_file *bv_store_file(const bv_store *s) { return s->f; }
const bv_file *bv_store_base(const bv_store *s) { return s->base; }
uint32_t bv_store_step(const bv_store *s) { return s->opt.step; }

int bv_store_open_step(const bv_store *s, uint32_t step, bv_store **out, bv_diag *d) {
  bv_store_options so = s->opt;
  so.step = step;
  return bv_store_open(bv_file_path(bv_store_top(s)), s->comm, &so, out, d);
}
const bv_file *bv_store_top(const bv_store *s) { return s->top ? s->top : s->top_shared; }
uint32_t bv_store_level(const bv_store *s) { return s->opt.level; }
int bv_store_rank(const bv_store *s) { return s->rank; }
MPI_Comm bv_store_comm(const bv_store *s) { return s->comm; }
int bv_store_size(const bv_store *s) { return s->size; }
bv_transport bv_store_transport(const bv_store *s) { return s->opt.transport; }
int bv_store_nodes(const bv_store *s) { return s->nnodes; }
const char *bv_store_transport_why(const bv_store *s) { return s->why; }

const char *bv_transport_name(bv_transport t) {
  return t == BV_TRANSPORT_RMA    ? "rma"
         : t == BV_TRANSPORT_RR   ? "rr"
         : t == BV_TRANSPORT_AUTO ? "auto"
                                  : "?";
}
int bv_store_owner(const bv_store *s, uint64_t id) { return s->owner[id]; }
int bv_store_mapped(const bv_store *s, uint64_t id) {
  if (s->blend_a) return bv_store_mapped(s->blend_a, id) && bv_store_mapped(s->blend_b, id);
  return s->near[s->owner[id]];
}
int bv_store_maps_all(const bv_store *s) {
  if (s->blend_a) return bv_store_maps_all(s->blend_a) && bv_store_maps_all(s->blend_b);
  for (int r = 0; r < s->size; r++)
    if (!s->near[r]) return 0;
  return 1;
}
int bv_store_shares_node(const bv_store *s) { return s->opt.share_node; }

void bv_store_local(const bv_store *s, uint64_t *first, uint64_t *last, uint64_t *map_off,
                    uint64_t *map_len) {
  if (s->blend_a) s = s->blend_a;
  if (first) *first = s->first[s->rank];
  if (last) *last = s->first[s->rank + 1];
  if (map_off) *map_off = s->map_start[s->rank];
  if (map_len) *map_len = s->map_len[s->rank];
}

static uint64_t stored_cost(const bv_brick_entry *e) {
  if (e->flags & BV_BRICK_NO_PAYLOAD) return 0;
  return (e->stored_size + BV_PAGE_ALIGN - 1) / BV_PAGE_ALIGN * BV_PAGE_ALIGN;
}

/* Contiguous Morton ranges balanced by stored bytes. Every rank computes the
 * same assignment from the same table, so no communication is needed. */
static int assign_owners(bv_store *s) {
  const bv_header *h = bv_file_header(s->f);
  const uint64_t *order = bv_file_morton_order(s->f);
  const uint64_t n = h->nbricks, P = (uint64_t)s->size;
  s->owner = malloc(sizeof *s->owner * n);
  s->checked = calloc(n ? n : 1, sizeof *s->checked);
  s->first = calloc(P + 1, sizeof *s->first);
  s->map_start = calloc(P, sizeof *s->map_start);
  s->map_len = calloc(P, sizeof *s->map_len);
  if (!s->owner || !s->checked || !s->first || !s->map_start || !s->map_len) return BV_ENOMEM;
  unsigned __int128 total = 0, before = 0;
  for (uint64_t k = 0; k < n; k++) total += stored_cost(bv_file_entry(s->f, order[k]));
  uint64_t cur = 0;
  for (uint64_t k = 0; k < n; k++) {
    const bv_brick_entry *e = bv_file_entry(s->f, order[k]);
    uint64_t c = stored_cost(e), r;
    if (total == 0)
      r = k * P / n;
    else
      r = (uint64_t)((2 * before + c) * P / (2 * total)); /* by the brick's midpoint */
    if (r >= P) r = P - 1;
    if (r < cur) r = cur; /* monotone, so ranges stay contiguous */
    while (cur < r) s->first[++cur] = k;
    s->owner[order[k]] = (int32_t)r;
    before += c;
  }
  while (cur < P) s->first[++cur] = n;
  for (uint64_t r = 0; r < P; r++) {
    uint64_t lo = UINT64_MAX, hi = 0;
    for (uint64_t k = s->first[r]; k < s->first[r + 1]; k++) {
      const bv_brick_entry *e = bv_file_entry(s->f, order[k]);
      if (e->flags & BV_BRICK_NO_PAYLOAD) continue;
      /* payloads lie in Morton order, except references to earlier steps' */
      lo = e->offset < lo ? e->offset : lo;
      hi = e->offset + e->stored_size > hi ? e->offset + e->stored_size : hi;
    }
    s->map_start[r] = lo == UINT64_MAX ? 0 : lo;
    s->map_len[r] = lo == UINT64_MAX ? 0 : hi - lo;
  }
  return 0;
}

void bv__store_free(bv_store *s) {
  if (s->map_base) munmap(s->map_base, s->map_bytes);
  if (s->slots) {
    for (int i = 0; i < s->cap; i++) {
      free(s->slots[i].data);
      free(s->slots[i].stored);
    }
  }
  free(s->slots);
  free(s->slot_of);
  free(s->owner);
  free((void *)s->checked);
  free(s->near);
  free(s->first);
  free(s->map_start);
  free(s->map_len);
  if (!s->base_shared) bv_file_close(s->top);
  bv_file_close(s->blend_file);
  pthread_mutex_destroy(&s->lock);
  pthread_cond_destroy(&s->cond);
  if (s->blend_a == NULL) MPI_Comm_free(&s->comm); /* (a blend's is its first step's) */
  free(s);
}

/* near[r] = 1 for this rank and, with share_node, for every rank on its
 * node. Collective over s->comm (MPI_Comm_split_type, then an allgather of
 * the node's ranks), after every rank opened the file. */
static int node_ranks(bv_store *s, bv_diag *d) {
  s->near = calloc((size_t)s->size, 1);
  int *ranks = s->opt.share_node ? malloc(sizeof *ranks * (size_t)s->size) : NULL;
  int rc = s->near == NULL || (s->opt.share_node && ranks == NULL)
               ? bv_diag_set(d, BV_ENOMEM, "out of memory")
               : 0;
  if ((rc = bv_mpi_agree(s->comm, rc, d)) != 0 || !s->opt.share_node || s->size == 1) {
    if (rc == 0) s->near[s->rank] = 1;
    free(ranks);
    return rc;
  }
  MPI_Comm node;
  if (MPI_Comm_split_type(s->comm, MPI_COMM_TYPE_SHARED, s->rank, MPI_INFO_NULL, &node) !=
      MPI_SUCCESS) {
    free(ranks);
    return bv_diag_set(d, BV_EMPI, "MPI_Comm_split_type failed");
  }
  int n = 0;
  MPI_Comm_size(node, &n);
  if (MPI_Allgather(&s->rank, 1, MPI_INT, ranks, 1, MPI_INT, node) != MPI_SUCCESS)
    rc = bv_diag_set(d, BV_EMPI, "MPI_Allgather over the node's ranks failed");
  for (int i = 0; rc == 0 && i < n; i++)
    if (ranks[i] >= 0 && ranks[i] < s->size) s->near[ranks[i]] = 1;
  s->near[s->rank] = 1;
  free(ranks);
  MPI_Comm_free(&node);
  return rc;
}

/* Maps the ranges of the near ranks: one mapping from the lowest start to
 * the highest end (what lies between them is never touched), from a 2 MiB
 * boundary of the file, with huge-page advice, so that the kernel may read
 * it in 2 MiB folios and map each with one page-table entry: first touches
 * of 4 KiB pages cost more than reading them where page faults are dear
 * (measured on a 1.5 GB file: a first frame's first touches and hashes
 * 0.46-0.50 s of thread time, 0.07-0.08 s mapped this way; README, "First
 * frame"). Advice only: 4 KiB pages still work. */
static int map_ranges(bv_store *s, const char *path, bv_diag *d) {
  uint64_t lo = UINT64_MAX, hi = 0;
  for (int r = 0; r < s->size; r++)
    if (s->near[r] && s->map_len[r] > 0) {
      lo = s->map_start[r] < lo ? s->map_start[r] : lo;
      hi = s->map_start[r] + s->map_len[r] > hi ? s->map_start[r] + s->map_len[r] : hi;
    }
  if (lo == UINT64_MAX) return 0;
  s->map_lo = lo / BV_MAP_ALIGN * BV_MAP_ALIGN;
  s->map_bytes = (size_t)((hi + BV_MAP_ALIGN - 1) / BV_MAP_ALIGN * BV_MAP_ALIGN - s->map_lo);
  void *mb = mmap(NULL, s->map_bytes, PROT_READ, MAP_SHARED, bv_file_fd(s->f), (off_t)s->map_lo);
  if (mb == MAP_FAILED)
    return bv_diag_set(d, BV_EIO, "%s: rank %d: cannot map bytes [%llu, +%llu): %s", path, s->rank,
                       (unsigned long long)lo, (unsigned long long)(hi - lo), strerror(errno));
#ifdef MADV_HUGEPAGE
  (void)madvise(mb, s->map_bytes, MADV_HUGEPAGE);
#endif
  s->map_base = mb;
  if (s->map_len[s->rank] > 0) s->map = (unsigned char *)mb + (s->map_start[s->rank] - s->map_lo);
  return 0;
}

/* Where brick e's payload is in this rank's mapping (its owner near). */
static const unsigned char *mapped(const bv_store *s, const bv_brick_entry *e) {
  return (const unsigned char *)s->map_base + (e->offset - s->map_lo);
}

/* The number of nodes the ranks run on: the leaders of the
 * MPI_COMM_TYPE_SHARED groups, counted. Collective over s->comm. */
static int count_nodes(bv_store *s, bv_diag *d) {
  s->nnodes = 1;
  if (s->size == 1) return 0;
  MPI_Comm node;
  if (MPI_Comm_split_type(s->comm, MPI_COMM_TYPE_SHARED, s->rank, MPI_INFO_NULL, &node) !=
      MPI_SUCCESS)
    return bv_diag_set(d, BV_EMPI, "MPI_Comm_split_type failed");
  int nr = 0, leader;
  MPI_Comm_rank(node, &nr);
  leader = nr == 0;
  MPI_Comm_free(&node);
  if (MPI_Allreduce(&leader, &s->nnodes, 1, MPI_INT, MPI_SUM, s->comm) != MPI_SUCCESS)
    return bv_diag_set(d, BV_EMPI, "MPI_Allreduce counting the nodes failed");
  return 0;
}

/* Resolves BV_TRANSPORT_AUTO (bv_store.h): the same answer on every rank. */
static void choose_transport(bv_store *s) {
  s->why = "asked";
  if (s->opt.transport == BV_TRANSPORT_AUTO) {
    s->asked_auto = 1;
    if (s->nnodes <= 1) {
      s->opt.transport = BV_TRANSPORT_RMA;
      s->why = "one node";
    } else {
      s->opt.transport = BV_TRANSPORT_RR;
      snprintf(s->why_buf, sizeof s->why_buf, "%d nodes", s->nnodes);
      s->why = s->why_buf;
    }
  }
  s->ops = s->opt.transport == BV_TRANSPORT_RR ? &bv__fetch_rr_ops : &bv__fetch_rma_ops;
}

/* Opens the store of opt->level on the file base (NULL: opens path). */
/* The largest stored brick and the cache's slots, within the budget. */
int bv__store_setup_cache(bv_store *s, const char *path, bv_diag *d) {
  const bv_header *h = bv_file_header(s->f);
  s->brick_bytes = bv_file_brick_bytes(s->f);
  for (uint64_t i = 0; i < h->nbricks; i++) {
    const bv_brick_entry *e = bv_file_entry(s->f, i);
    if (!(e->flags & BV_BRICK_NO_PAYLOAD) && e->stored_size > s->max_stored)
      s->max_stored = (size_t)e->stored_size;
  }
  uint64_t want = s->opt.cache_bytes / (s->brick_bytes ? s->brick_bytes : 1);
  if (want < 1) want = 1;
  if (want > h->nbricks) want = h->nbricks;
  s->nslots = s->cap = (int)want;
  s->slots = calloc((size_t)s->cap, sizeof *s->slots);
  s->slot_of = malloc(sizeof *s->slot_of * h->nbricks);
  if (s->slots == NULL || s->slot_of == NULL)
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory for the cache", path);
  for (uint64_t i = 0; i < h->nbricks; i++) s->slot_of[i] = -1;
  for (int i = 0; i < s->cap; i++) s->slots[i].id = -1;
  return 0;
}

/* The file (or base's level), its owners and the cache, on this rank. */
static int open_local(bv_store *s, const char *path, const bv_file *top, bv_diag *d) {
  int rc = 0;
  if (top != NULL) {
    s->top_shared = top;
    s->base_shared = 1;
  } else if ((rc = bv_file_open(path, &s->top, d)) == 0) {
    top = s->top;
  }
  const uint32_t T = rc == 0 ? bv_file_steps(top) : 0;
  if (rc == 0 && s->opt.step >= T)
    rc = T == 1 ? bv_diag_set(d, BV_EINVAL, "%s: time %u: the store holds one time step (0)", path,
                              s->opt.step)
                : bv_diag_set(d, BV_EINVAL, "%s: time %u: the store holds time steps 0 .. %u", path,
                              s->opt.step, T - 1);
  if (rc == 0) s->base = bv_file_step(top, s->opt.step);
  const uint32_t nl = rc == 0 ? bv_file_levels(s->base) : 0;
  if (rc == 0 && s->opt.level >= nl)
    rc = bv_diag_set(d, BV_EINVAL, "%s: level of detail %u: the file has level%s 0%s%u", path,
                     s->opt.level, nl > 1 ? "s" : "", nl > 1 ? " .. " : "", nl > 1 ? nl - 1 : 0);
  if (rc == 0) s->f = bv_file_level(s->base, s->opt.level);
  if (rc == 0 && assign_owners(s) != 0) rc = bv_diag_set(d, BV_ENOMEM, "%s: out of memory", path);
  return rc == 0 ? bv__store_setup_cache(s, path, d) : rc;
}

/* The transport's start, agreed; on one node whose MPI cannot make the
 * windows, messages instead (when the transport was left to choose). */
static int start_transport(bv_store *s, bv_diag *d) {
  int rc = bv_mpi_agree(s->comm, s->ops->init(s, d), d);
  if (rc != 0 && s->asked_auto && s->ops == &bv__fetch_rma_ops) {
    s->ops->fini(s);
    s->opt.transport = BV_TRANSPORT_RR;
    s->ops = &bv__fetch_rr_ops;
    s->why = "windows failed";
    rc = bv_mpi_agree(s->comm, s->ops->init(s, d), d);
  }
  if (rc != 0) s->ops->fini(s);
  return rc;
}

static int open_store(const char *path, const bv_file *top, MPI_Comm comm,
                      const bv_store_options *opt, bv_store **out, bv_diag *d) {
  *out = NULL;
  bv_store *s = calloc(1, sizeof *s);
  if (s == NULL) return bv_diag_set(d, BV_ENOMEM, "%s: out of memory", path);
  bv_store_options defaults = BV_STORE_OPTIONS_DEFAULTS;
  s->opt = opt ? *opt : defaults;
  pthread_mutex_init(&s->lock, NULL);
  pthread_cond_init(&s->cond, NULL);
  /* A private communicator whose errors return instead of aborting. */
  if (MPI_Comm_dup(comm, &s->comm) != MPI_SUCCESS) {
    free(s);
    return bv_diag_set(d, BV_EMPI, "%s: MPI_Comm_dup failed", path);
  }
  MPI_Comm_set_errhandler(s->comm, MPI_ERRORS_RETURN);
  MPI_Comm_rank(s->comm, &s->rank);
  MPI_Comm_size(s->comm, &s->size);
  s->ops = &bv__fetch_rma_ops; /* until choose_transport */
  int rc = count_nodes(s, d);
  if (rc == 0 && (unsigned)s->opt.transport > BV_TRANSPORT_AUTO)
    rc = bv_diag_set(d, BV_EINVAL, "%s: unknown transport %d", path, (int)s->opt.transport);
  if (rc == 0) choose_transport(s);
  if (rc == 0) rc = open_local(s, path, top, d);
  if ((rc = bv_mpi_agree(s->comm, rc, d)) == 0) { /* every rank got here: the collective steps */
    if ((rc = node_ranks(s, d)) == 0) rc = map_ranges(s, path, d);
    if ((rc = bv_mpi_agree(s->comm, rc, d)) == 0) rc = start_transport(s, d);
  }
  if (rc != 0) {
    bv__store_free(s);
    return rc;
  }
  *out = s;
  return 0;
}

int bv_store_open(const char *path, MPI_Comm comm, const bv_store_options *opt, bv_store **out,
                  bv_diag *d) {
  int rc = open_store(path, NULL, comm, opt, out, d);
  bv_store *s = *out;
  if (rc != 0 || !s->opt.all_levels || s->opt.level != 0) return rc;
  /* Every level a store of its own: each rank owns a balanced share of each
   * level, and a level's bricks never evict another's. Collective, in level
   * order on every rank. */
  for (uint32_t l = 1; l < bv_file_levels(s->base); l++) {
    bv_store_options lo = s->opt;
    lo.level = l;
    lo.all_levels = 0;
    if ((rc = open_store(path, bv_store_top(s), comm, &lo, &s->sub[l], d)) != 0) {
      bv_store_close(s);
      *out = NULL;
      return rc;
    }
    s->sub[l]->why = s->why;
  }
  return 0;
}

bv_store *bv_store_at_level(const bv_store *s, uint32_t l) {
  if (l == s->opt.level) return (bv_store *)s;
  return l < BV_MAX_LEVELS && s->opt.level == 0 ? s->sub[l] : NULL;
}

int bv_store_attach(bv_store *s, const void *key, void *data, bv_store_detach_fn detach,
                    bv_diag *d) {
  if (s->blend_a) return bv_store_attach(s->blend_a, key, data, detach, d);
  if (bv_store_attachment(s, key) != NULL || key == NULL)
    return bv_diag_set(d, BV_EINVAL, "store attachment key already in use");
  if (s->natt == BV_STORE_ATTACHMENTS)
    return bv_diag_set(d, BV_ENOMEM, "store attachment table full (%d)", BV_STORE_ATTACHMENTS);
  s->att[s->natt].key = key;
  s->att[s->natt].data = data;
  s->att[s->natt].detach = detach;
  s->natt++;
  return 0;
}

void *bv_store_attachment(const bv_store *s, const void *key) {
  if (s->blend_a) return bv_store_attachment(s->blend_a, key);
  for (int i = 0; i < s->natt; i++)
    if (s->att[i].key == key) return s->att[i].data;
  return NULL;
}

void bv_store_close(bv_store *s) {
  if (s == NULL) return;
  for (int i = s->natt - 1; i >= 0; i--)
    if (s->att[i].detach) s->att[i].detach(s->att[i].data);
  s->natt = 0;
  for (uint32_t l = BV_MAX_LEVELS - 1; l > 0; l--) { /* before the file they share closes */
    bv_store_close(s->sub[l]);
    s->sub[l] = NULL;
  }
  if (s->blend_a) { /* local: its steps' stores stay open, and fetch for them */
    bv__store_free(s);
    return;
  }
  /* Complete prefetches nobody consumed, so no transfer outlives the window. */
  for (int i = 0; i < s->cap; i++)
    if (s->slots[i].pending) {
      s->ops->wait(s, &s->slots[i].req);
      s->slots[i].pending = 0;
    }
  MPI_Barrier(s->comm);
  s->ops->fini(s);
  bv__store_free(s);
}

/* Finds a slot for a new brick, lock held. Evicts the next unpinned,
 * unreserved READY slot in CLOCK order; otherwise, if allow_overflow, adds a
 * slot beyond the budget. Returns -1 if none. */
static int get_slot(bv_store *s, int allow_overflow) {
  for (int pass = 0; pass < 2 * s->nslots + 1; pass++) {
    int i = s->hand;
    s->hand = (s->hand + 1) % s->nslots;
    bv_slot *sl = &s->slots[i];
    if (sl->state == SLOT_FREE) return i;
    /* Pinned, loading and prefetched-but-not-yet-acquired bricks stay, so a
     * prefetch never costs a second transfer of the same brick. */
    if (sl->pins > 0 || sl->state == SLOT_LOADING || sl->reserved) continue;
    if (sl->ref) {
      sl->ref = 0;
      continue;
    }
    s->slot_of[sl->id] = -1;
    sl->id = -1;
    sl->state = SLOT_FREE;
    s->c.evictions++;
    return i;
  }
  if (!allow_overflow) return -1;
  for (int i = s->nslots; i < s->cap; i++)
    if (s->slots[i].state == SLOT_FREE) return i;
  bv_slot *ns = realloc(s->slots, sizeof *ns * (size_t)(s->cap + 1));
  if (ns == NULL) return -1;
  s->slots = ns;
  memset(&s->slots[s->cap], 0, sizeof *ns);
  s->slots[s->cap].id = -1;
  s->slots[s->cap].overflow = 1;
  return s->cap++;
}

static int ensure_buffers(bv_store *s, bv_slot *sl, int need_stored) {
  if (sl->data == NULL && (sl->data = malloc(s->brick_bytes)) == NULL) return BV_ENOMEM;
  if (need_stored && sl->stored == NULL && (sl->stored = malloc(s->max_stored)) == NULL)
    return BV_ENOMEM;
  return 0;
}

/* Starts the remote transfer of brick id into slot sl (lock held). */
static int start_fetch(bv_store *s, uint64_t id, bv_slot *sl) {
  const bv_brick_entry *e = bv_file_entry(s->f, id);
  int owner = s->owner[id];
  int compressed = e->codec != BV_CODEC_NONE;
  int rc = ensure_buffers(s, sl, compressed);
  if (rc != 0) return rc;
  uint64_t disp = e->offset - s->map_start[owner];
  rc = s->ops->start(s, owner, disp, (size_t)e->stored_size, compressed ? sl->stored : sl->data,
                     &sl->req);
  if (rc == 0) {
    s->c.remote_fetches++;
    s->c.bytes_fetched += e->stored_size;
  }
  return rc;
}

/* Completes loading brick id into sl without the lock: waits for a started
 * transfer (started != 0) or fetches, decompresses, checks. */
static int finish_load(bv_store *s, uint64_t id, bv_slot *sl, int started, bv_diag *d) {
  const bv_brick_entry *e = bv_file_entry(s->f, id);
  const char *path = bv_file_path(s->f);
  int owner = s->owner[id], rc;
  double t0 = bv_now(), tw = 0, tz = 0;
  if (s->blend_a) {
    if ((rc = ensure_buffers(s, sl, 0)) != 0)
      return bv_diag_set(d, rc, "%s: out of memory for brick %llu", path, (unsigned long long)id);
    return bv__blend_brick(s, id, sl->data, d);
  }
  if (s->near[owner]) {
    /* Mapped but compressed: decompress from the mapping. */
    if ((rc = ensure_buffers(s, sl, 0)) != 0)
      return bv_diag_set(d, rc, "%s: out of memory for brick %llu", path, (unsigned long long)id);
    rc = bv_file_decode_payload(s->f, id, mapped(s, e), sl->data, s->opt.verify, d);
    tz = bv_now() - t0;
  } else {
    if (!started) {
      pthread_mutex_lock(&s->lock);
      rc = start_fetch(s, id, sl);
      pthread_mutex_unlock(&s->lock);
      if (rc != 0)
        return bv_diag_set(d, rc, "%s: brick %llu: fetch from rank %d failed to start", path,
                           (unsigned long long)id, owner);
    }
    bv_progress_waiting("a brick", owner);
    rc = s->ops->wait(s, &sl->req);
    tw = bv_now() - t0;
    if (rc != 0)
      return bv_diag_set(d, rc, "%s: brick %llu: fetch from rank %d failed", path,
                         (unsigned long long)id, owner);
    if (e->codec != BV_CODEC_NONE) {
      double t1 = bv_now();
      rc = bv_file_decode_payload(s->f, id, sl->stored, sl->data, s->opt.verify, d);
      tz = bv_now() - t1;
    } else if (s->opt.verify && bv__hash_check(sl->data, s->brick_bytes) != e->checksum) {
      rc = BV_ECHECKSUM;
    }
    if (rc == BV_ECHECKSUM || rc == BV_ECODEC)
      rc = bv_diag_set(d, rc, "%s: brick %llu (owner rank %d): %s after fetch", path,
                       (unsigned long long)id, owner,
                       rc == BV_ECHECKSUM ? "checksum mismatch" : "payload does not decode");
  }
  if (rc == BV_ECHECKSUM && s->near[owner])
    rc = bv_diag_set(d, rc, "%s: brick %llu (owner rank %d): checksum mismatch", path,
                     (unsigned long long)id, owner);
  pthread_mutex_lock(&s->lock);
  s->c.fetch_wait_s += tw;
  if (e->codec != BV_CODEC_NONE) {
    s->c.decompressions++;
    s->c.decompress_s += tz;
  }
  pthread_mutex_unlock(&s->lock);
  return rc;
}

static void free_slot_locked(bv_store *s, int si) {
  bv_slot *sl = &s->slots[si];
  if (sl->id >= 0 && s->slot_of[sl->id] == si) s->slot_of[sl->id] = -1;
  sl->id = -1;
  sl->state = SLOT_FREE;
  sl->err = 0;
  sl->reserved = 0;
  if (sl->overflow) {
    free(sl->data);
    free(sl->stored);
    sl->data = sl->stored = NULL;
  }
}

/* Loads brick id into slot si with the lock released around the work, and
 * publishes the result (READY or FAILED) to waiters. Lock held on entry and
 * exit. Slots may move (realloc) while unlocked, so the work uses a copy. */
static int load_into_slot(bv_store *s, int si, uint64_t id, int started, bv_diag *d) {
  bv_slot tmp = s->slots[si];
  pthread_mutex_unlock(&s->lock);
  int rc = finish_load(s, id, &tmp, started, d);
  pthread_mutex_lock(&s->lock);
  bv_slot *sl = &s->slots[si];
  sl->data = tmp.data;
  sl->stored = tmp.stored;
  sl->state = rc == 0 ? SLOT_READY : SLOT_FAILED;
  sl->err = rc;
  pthread_cond_broadcast(&s->cond);
  return rc;
}

/* A brick this rank maps, uncompressed: lent in place. Zero-copy bricks
 * are hashed once, at their first use. */
static int acquire_mapped(bv_store *s, const bv_brick_entry *e, uint64_t id, bv_brick_view *v,
                          bv_diag *d) {
  v->data = mapped(s, e);
  uint8_t st = s->opt.verify ? atomic_load(&s->checked[id]) : 1;
  if (st == 0) {
    st = bv__hash_check(v->data, s->brick_bytes) == e->checksum ? 1 : 2;
    atomic_store(&s->checked[id], st);
  }
  if (st == 2) {
    v->data = NULL;
    return bv_diag_set(d, BV_ECHECKSUM, "%s: brick %llu (owner rank %d): checksum mismatch",
                       bv_file_path(s->f), (unsigned long long)id, s->owner[id]);
  }
  pthread_mutex_lock(&s->lock);
  s->c.local_hits++;
  pthread_mutex_unlock(&s->lock);
  return 0;
}

/* A brick in cache slot si (s->lock held; released on return): pinned, and
 * its load completed or waited for. */
static int acquire_cached(bv_store *s, int si, uint64_t id, bv_brick_view *v, bv_diag *d) {
  bv_slot *sl = &s->slots[si];
  sl->pins++;
  sl->ref = 1;
  sl->reserved = 0;
  if (sl->state == SLOT_LOADING && sl->pending) {
    /* A prefetch is in flight and nobody completes it: this thread does. */
    sl->pending = 0;
    load_into_slot(s, si, id, 1, d);
  }
  while (s->slots[si].state == SLOT_LOADING) pthread_cond_wait(&s->cond, &s->lock);
  sl = &s->slots[si];
  if (sl->state == SLOT_FAILED) {
    int rc = sl->err;
    if (--sl->pins == 0) free_slot_locked(s, si);
    pthread_mutex_unlock(&s->lock);
    return bv_diag_set(d, rc, "%s: brick %llu (owner rank %d): load failed: %s", bv_file_path(s->f),
                       (unsigned long long)id, s->owner[id], bv_strerror(rc));
  }
  s->c.cache_hits++;
  v->data = sl->data;
  v->slot = si;
  pthread_mutex_unlock(&s->lock);
  return 0;
}

/* A brick in no slot (s->lock held; released on return): a slot taken and
 * the brick loaded into it. */
static int acquire_load(bv_store *s, uint64_t id, bv_brick_view *v, bv_diag *d) {
  int si = get_slot(s, 1);
  if (si < 0) {
    pthread_mutex_unlock(&s->lock);
    return bv_diag_set(d, BV_ENOMEM, "%s: out of memory for a cache slot", bv_file_path(s->f));
  }
  if (si >= s->nslots) s->c.overflow++;
  bv_slot *sl = &s->slots[si];
  sl->id = (int64_t)id;
  sl->state = SLOT_LOADING;
  sl->pins = 1;
  sl->ref = 1;
  sl->pending = 0;
  s->slot_of[id] = si;
  int rc = load_into_slot(s, si, id, 0, d);
  sl = &s->slots[si];
  if (rc != 0) {
    if (--sl->pins == 0) free_slot_locked(s, si);
  } else {
    v->data = sl->data;
    v->slot = si;
  }
  pthread_mutex_unlock(&s->lock);
  return rc;
}

int bv_store_acquire(bv_store *s, uint64_t id, bv_brick_view *v, bv_diag *d) {
  const bv_header *h = bv_file_header(s->f);
  if (id >= h->nbricks)
    return bv_diag_set(d, BV_EINVAL, "%s: brick %llu out of range (%llu bricks)",
                       bv_file_path(s->f), (unsigned long long)id, (unsigned long long)h->nbricks);
  const bv_brick_entry *e = bv_file_entry(s->f, id);
  v->id = id;
  v->flags = e->flags;
  v->value = e->value;
  v->slot = -1;
  v->data = NULL;
  if (e->flags & BV_BRICK_NO_PAYLOAD) {
    pthread_mutex_lock(&s->lock);
    s->c.constant_hits++;
    pthread_mutex_unlock(&s->lock);
    return 0;
  }
  if (s->near[s->owner[id]] && e->codec == BV_CODEC_NONE) return acquire_mapped(s, e, id, v, d);
  pthread_mutex_lock(&s->lock);
  const int si = s->slot_of[id];
  return si >= 0 ? acquire_cached(s, si, id, v, d) : acquire_load(s, id, v, d);
}

int bv_store_voxel(bv_store *s, const uint64_t ijk[3], double *value, bv_diag *d) {
  const bv_header *h = bv_file_header(s->f);
  uint64_t id = 0, at = 0;
  const uint64_t E = h->brick + 2 * BV_GHOST;
  for (int a = 2; a >= 0; a--) {
    if (ijk[a] >= h->dims[a])
      return bv_diag_set(d, BV_EINVAL, "%s: voxel %llu,%llu,%llu outside the volume",
                         bv_file_path(s->f), (unsigned long long)ijk[0], (unsigned long long)ijk[1],
                         (unsigned long long)ijk[2]);
    id = id * h->grid[a] + ijk[a] / h->brick;
    at = at * E + ijk[a] % h->brick + BV_GHOST;
  }
  bv_brick_view v;
  const int rc = bv_store_acquire(s, id, &v, d);
  if (rc != 0) return rc;
  *value = v.data ? bv_voxel_get(v.data, (int)bv_file_header(s->f)->type, at) : v.value;
  bv_store_release(s, &v);
  return 0;
}

void bv_store_release(bv_store *s, bv_brick_view *v) {
  if (v->slot < 0) return;
  pthread_mutex_lock(&s->lock);
  bv_slot *sl = &s->slots[v->slot];
  if (--sl->pins == 0 && sl->overflow) free_slot_locked(s, v->slot);
  pthread_mutex_unlock(&s->lock);
  v->slot = -1;
  v->data = NULL;
}

int bv_store_prefetch(bv_store *s, const uint64_t *ids, size_t n) {
  int started = 0;
  if (s->opt.no_prefetch) return 0;
  if (s->blend_a)
    return bv_store_prefetch(s->blend_a, ids, n) + bv_store_prefetch(s->blend_b, ids, n);
  const uint64_t nb = bv_file_header(s->f)->nbricks;
  pthread_mutex_lock(&s->lock);
  for (size_t k = 0; k < n; k++) {
    uint64_t id = ids[k];
    if (id >= nb) continue;
    const bv_brick_entry *e = bv_file_entry(s->f, id);
    if ((e->flags & BV_BRICK_NO_PAYLOAD) || s->near[s->owner[id]] || s->slot_of[id] >= 0) continue;
    int si = get_slot(s, 0);
    if (si < 0) break;
    bv_slot *sl = &s->slots[si];
    if (start_fetch(s, id, sl) != 0) {
      sl->state = SLOT_FREE;
      break;
    }
    sl->id = (int64_t)id;
    sl->state = SLOT_LOADING;
    sl->pins = 0;
    sl->ref = 1;
    sl->pending = 1;
    sl->reserved = 1;
    s->slot_of[id] = si;
    s->c.prefetches++;
    started++;
  }
  pthread_mutex_unlock(&s->lock);
  return started;
}

/* Whether two steps' entries of a brick name the same payload (a brick the
 * later step kept, stored once and referenced). */
static int same_payload(const bv_brick_entry *a, const bv_brick_entry *b) {
  return a->offset == b->offset && a->stored_size == b->stored_size;
}

/* dst's slot for brick id, holding a copy of src's decoded sl (both locks held). */
static int adopt_one(bv_store *dst, uint64_t id, const bv_slot *sl) {
  const int si = get_slot(dst, 0);
  if (si < 0) return 0;
  bv_slot *t = &dst->slots[si];
  if (ensure_buffers(dst, t, 0) != 0) return 0;
  memcpy(t->data, sl->data, dst->brick_bytes);
  t->id = (int64_t)id;
  t->state = SLOT_READY;
  t->pins = t->pending = t->reserved = t->err = 0;
  t->ref = 1;
  dst->slot_of[id] = si;
  dst->c.adopted++;
  return 1;
}

uint64_t bv_store_adopt(bv_store *dst, bv_store *src) {
  if (dst == NULL || src == NULL || dst == src || dst->blend_a || src->blend_a) return 0;
  const bv_header *hd = bv_file_header(dst->f), *hs = bv_file_header(src->f);
  uint64_t n = 0;
  if (hd->nbricks == hs->nbricks && dst->brick_bytes == src->brick_bytes) {
    pthread_mutex_lock(&src->lock);
    pthread_mutex_lock(&dst->lock);
    for (int i = 0; i < src->cap; i++) {
      const bv_slot *sl = &src->slots[i];
      if (sl->state != SLOT_READY || sl->id < 0 || sl->data == NULL) continue;
      const uint64_t id = (uint64_t)sl->id;
      const bv_brick_entry *a = bv_file_entry(src->f, id), *b = bv_file_entry(dst->f, id);
      if ((b->flags & BV_BRICK_NO_PAYLOAD) || !same_payload(a, b) || dst->slot_of[id] >= 0)
        continue;
      if (!adopt_one(dst, id, sl)) break; /* dst's budget is full */
      n++;
    }
    pthread_mutex_unlock(&dst->lock);
    pthread_mutex_unlock(&src->lock);
  }
  for (uint32_t l = 1; l < BV_MAX_LEVELS; l++) n += bv_store_adopt(dst->sub[l], src->sub[l]);
  return n;
}

int bv_store_prefetch_changed(bv_store *next, bv_store *cur, uint64_t **ids, size_t *n) {
  *ids = NULL, *n = 0;
  if (next == NULL || cur == NULL || next == cur || next->blend_a || cur->blend_a ||
      bv_file_header(next->f)->nbricks != bv_file_header(cur->f)->nbricks)
    return 0;
  pthread_mutex_lock(&cur->lock);
  uint64_t *v = malloc(sizeof *v * (size_t)(cur->cap > 0 ? cur->cap : 1));
  size_t k = 0;
  for (int i = 0; v != NULL && i < cur->cap; i++) {
    const bv_slot *sl = &cur->slots[i];
    if (sl->state != SLOT_READY || sl->id < 0) continue;
    const bv_brick_entry *a = bv_file_entry(cur->f, (uint64_t)sl->id),
                         *b = bv_file_entry(next->f, (uint64_t)sl->id);
    if (!(b->flags & BV_BRICK_NO_PAYLOAD) && !same_payload(a, b)) v[k++] = (uint64_t)sl->id;
  }
  pthread_mutex_unlock(&cur->lock);
  *ids = v, *n = k;
  return k ? bv_store_prefetch(next, v, k) : 0;
}

void bv_store_unreserve(bv_store *s, const uint64_t *ids, size_t n) {
  if (s->blend_a) {
    bv_store_unreserve(s->blend_a, ids, n);
    bv_store_unreserve(s->blend_b, ids, n);
    return;
  }
  const uint64_t nb = bv_file_header(s->f)->nbricks;
  pthread_mutex_lock(&s->lock);
  for (size_t k = 0; k < n; k++) {
    if (ids[k] >= nb) continue;
    int si = s->slot_of[ids[k]];
    if (si >= 0) s->slots[si].reserved = 0;
  }
  pthread_mutex_unlock(&s->lock);
}

static void add_counters(bv_store_counters *c, const bv_store_counters *e) {
  c->local_hits += e->local_hits;
  c->constant_hits += e->constant_hits;
  c->cache_hits += e->cache_hits;
  c->remote_fetches += e->remote_fetches;
  c->bytes_fetched += e->bytes_fetched;
  c->decompressions += e->decompressions;
  c->evictions += e->evictions;
  c->prefetches += e->prefetches;
  c->overflow += e->overflow;
  c->adopted += e->adopted;
  c->fetch_wait_s += e->fetch_wait_s;
  c->decompress_s += e->decompress_s;
}

void bv_store_get_counters(bv_store *s, bv_store_counters *c) {
  pthread_mutex_lock(&s->lock);
  *c = s->c;
  pthread_mutex_unlock(&s->lock);
  bv_store_counters e;
  for (uint32_t l = 1; l < BV_MAX_LEVELS; l++) {
    if (s->sub[l] == NULL) continue;
    bv_store_get_counters(s->sub[l], &e);
    add_counters(c, &e);
  }
  for (int k = 0; s->blend_file != NULL && k < 2; k++) { /* what its steps fetched for it */
    bv_store_get_counters(k ? s->blend_b : s->blend_a, &e);
    add_counters(c, &e);
  }
}

void bv_store_reset_counters(bv_store *s) {
  pthread_mutex_lock(&s->lock);
  memset(&s->c, 0, sizeof s->c);
  pthread_mutex_unlock(&s->lock);
  for (uint32_t l = 1; l < BV_MAX_LEVELS; l++)
    if (s->sub[l] != NULL) bv_store_reset_counters(s->sub[l]);
}

char *bv_store_counters_json(const bv_store_counters *c, int rank) {
  cJSON *o = cJSON_CreateObject();
  if (o == NULL) return NULL;
  cJSON_AddNumberToObject(o, "rank", rank);
  cJSON_AddNumberToObject(o, "local_hits", (double)c->local_hits);
  cJSON_AddNumberToObject(o, "constant_hits", (double)c->constant_hits);
  cJSON_AddNumberToObject(o, "cache_hits", (double)c->cache_hits);
  cJSON_AddNumberToObject(o, "remote_fetches", (double)c->remote_fetches);
  cJSON_AddNumberToObject(o, "bytes_fetched", (double)c->bytes_fetched);
  cJSON_AddNumberToObject(o, "decompressions", (double)c->decompressions);
  cJSON_AddNumberToObject(o, "evictions", (double)c->evictions);
  cJSON_AddNumberToObject(o, "prefetches", (double)c->prefetches);
  cJSON_AddNumberToObject(o, "overflow", (double)c->overflow);
  cJSON_AddNumberToObject(o, "fetch_wait_s", c->fetch_wait_s);
  cJSON_AddNumberToObject(o, "decompress_s", c->decompress_s);
  char *s = cJSON_PrintUnformatted(o);
  cJSON_Delete(o);
  return s;
}
