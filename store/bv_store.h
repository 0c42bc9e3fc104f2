/* bv_store.h - the distributed brick store.
 *
 * Every rank of a communicator opens the same brick file. Bricks are assigned
 * to ranks as contiguous Morton ranges balanced by stored bytes, so each
 * rank's share is one contiguous file range, and each rank memory-maps only
 * that range (with share_node, the ranges of every rank on its node). Other
 * bricks are fetched on demand from their owner through a bounded cache. A process started without
 * mpirun is a one-rank run that owns everything.
 *
 * MPI must be initialised with MPI_THREAD_MULTIPLE if several threads use a
 * store (bv_store_open checks the provided level and says so).
 *
 * Pin/release contract (as in SQLite's page cache):
 *  - Each successful bv_store_acquire pins one brick and must be matched by
 *    exactly one bv_store_release of the same view, from any thread.
 *  - A pinned brick's data stays valid and unchanged until its release; it is
 *    never evicted while pinned.
 *  - Unpinned bricks may be evicted at any time (CLOCK order).
 *  - The cache holds at most its byte budget of unpinned bricks. When every
 *    slot is pinned, an acquire still succeeds: the brick gets a slot beyond
 *    the budget that is freed on release, so memory is bounded by the budget
 *    plus the bricks pinned at one time, and a budget of one brick works with
 *    any number of threads.
 *  - Views of EMPTY/HOMOGENEOUS bricks carry no data (view.data == NULL): the
 *    value is view.value. Views of owned uncompressed bricks (with
 *    share_node, those of any rank on the node) point into the rank's
 *    mapping (zero copy).
 *  - All bricks must be released before bv_store_close.
 */
#ifndef BV_STORE_H
#define BV_STORE_H

#include <mpi.h>
#include <stddef.h>
#include <stdint.h>

#include "bv_error.h"
#include "bv_file.h"
#include "bv_format.h"

#ifdef __cplusplus
extern "C" {
#endif

/* How bricks (and, in the renderer, tiles and images) travel between ranks.
 * BV_TRANSPORT_AUTO probes at open: every rank on one node (shared memory,
 * where Open MPI progresses one-sided operations passively) gives RMA, with
 * RR if the windows cannot be made there; ranks on several nodes give RR
 * (over TCP one-sided windows fail under MPI_THREAD_MULTIPLE, and where
 * they exist their passive progress is not guaranteed). */
typedef enum bv_transport {
  BV_TRANSPORT_RMA = 0, /* MPI-3 one-sided: MPI_Rget under MPI_Win_lock_all */
  BV_TRANSPORT_RR = 1,  /* two-sided request/reply messages answered by a helper thread */
  BV_TRANSPORT_AUTO = 2 /* chosen at open (the default) */
} bv_transport;

/* "rma", "rr" or "auto". */
const char *bv_transport_name(bv_transport t);

typedef struct bv_store_options {
  size_t cache_bytes; /* budget of the brick cache; at least one brick is kept */
  bv_transport transport;
  int verify;      /* check fetched/decompressed bricks against their checksum */
  uint32_t level;  /* the level of detail to serve (0: the volume itself) */
  int all_levels;  /* level 0 of a file with levels: open every level, each a store
                    * of its own (bv_store_at_level) with this cache budget */
  int share_node;  /* ranks on one node (MPI_COMM_TYPE_SHARED) also map one another's
                    * ranges and serve those bricks from the mapping, as their own,
                    * instead of fetching copies: the node's page cache holds the
                    * file once either way. 0: each rank maps only its range */
  int no_prefetch; /* bv_store_prefetch does nothing: every fetch waits on demand
                    * (to measure what prefetching saves) */
  uint32_t step;   /* the time step to serve (a file of time steps; 0 otherwise): its
                    * levels, owners and cache; bv_store_base is the step's level 0 */
} bv_store_options;

#define BV_STORE_OPTIONS_DEFAULTS                                                                  \
  { (size_t)256 << 20, BV_TRANSPORT_AUTO, 1, 0, 0, 0, 0, 0 }

typedef struct bv_store bv_store;

typedef struct bv_brick_view {
  uint64_t id;
  const void *data; /* (B+4)^3 voxels, or NULL for a constant brick */
  uint32_t flags;   /* the brick's table flags */
  double value;     /* value of a constant brick */
  int slot;         /* internal: cache slot, or -1 */
} bv_brick_view;

typedef struct bv_store_counters {
  uint64_t local_hits;     /* owned (or, with share_node, the node's) uncompressed bricks
                            * served from the mapping */
  uint64_t constant_hits;  /* EMPTY/HOMOGENEOUS bricks served from the table */
  uint64_t cache_hits;     /* bricks found in the cache (prefetched ones included) */
  uint64_t remote_fetches; /* bricks transferred from another rank */
  uint64_t bytes_fetched;
  uint64_t decompressions;
  uint64_t evictions;
  uint64_t prefetches; /* fetches started by bv_store_prefetch */
  uint64_t overflow;   /* acquires that needed a slot beyond the budget */
  uint64_t adopted;    /* bricks taken over from another step's store (bv_store_adopt) */
  double fetch_wait_s; /* time spent waiting for remote data */
  double decompress_s;
} bv_store_counters;

/* Collective over comm. Every rank reads and validates the header and the
 * table; if any rank fails, every rank returns an error (its own message, or
 * one saying which rank failed). */
int bv_store_open(const char *path, MPI_Comm comm, const bv_store_options *opt, bv_store **out,
                  bv_diag *d);
/* Collective. NULL does nothing. */
void bv_store_close(bv_store *s);

const bv_file *bv_store_file(const bv_store *s);
/* The step's level 0 (the same as bv_store_file unless the store serves a coarser level). */
const bv_file *bv_store_base(const bv_store *s);
/* The whole file (step 0's level 0): bv_file_steps, bv_file_step. */
const bv_file *bv_store_top(const bv_store *s);
/* The time step the store serves (bv_store_options.step). */
uint32_t bv_store_step(const bv_store *s);
/* Collective: the store of time step `step` of s's file, opened with s's
 * options (its cache, transport, levels), on s's ranks. */
int bv_store_open_step(const bv_store *s, uint32_t step, bv_store **out, bv_diag *d);
/* A time between two steps, as OpenVKL's time: the store of a time w
 * (0 < w < 1) of the way from a's step to b's (two stores of steps of one
 * file, opened with the same options), whose voxels are a + w (b - a) in
 * f32 (bv_file_blend gives its file; a missing voxel in either step is
 * missing), so a sample of it blends the two steps' samples. Its bricks
 * are made on a miss from a's and b's (acquired from their caches, which
 * fetch them from their owners) and kept in a cache of its own with a's
 * budget; prefetching goes to a and b, its counters add theirs, and its
 * communicator, transport and attachments are a's. With all_levels, its
 * levels blend theirs. Local (not collective): open one per time shown,
 * close it (bv_store_close, local too) before a and b. */
int bv_store_open_blend(bv_store *a, bv_store *b, double w, bv_store **out, bv_diag *d);
/* The time the store serves: its step, or a blend's step + w. */
double bv_store_time(const bv_store *s);
/* The level of detail the store serves (bv_store_options.level); its
 * bv_store_file is that level (bv_file_level). */
uint32_t bv_store_level(const bv_store *s);
/* Opened with all_levels: the store of level l (s itself for its own level),
 * whose bricks are owned, cached and prefetched apart from the others';
 * NULL for a level not open. Closed with s. The counters of s add up every
 * level's. */
bv_store *bv_store_at_level(const bv_store *s, uint32_t l);
int bv_store_rank(const bv_store *s);
/* The store's private communicator (a duplicate of the one it was opened on,
 * with errors returned rather than fatal). */
MPI_Comm bv_store_comm(const bv_store *s);

/* Attachments: data a user of the store keeps with it from call to call
 * (for example MPI windows on bv_store_comm, which are costly to create for
 * every call), found again by key and released when the store closes.
 *  - bv_store_attach records data under key (any address the caller owns;
 *    one attachment per key, at most BV_STORE_ATTACHMENTS). detach (may be
 *    NULL) is called with data by bv_store_close, in the reverse order of
 *    attaching, while bv_store_comm is still valid. A detach may be
 *    collective (MPI_Win_free) if every rank attached in the same order.
 *    Returns 0, BV_EINVAL for a key already attached, or BV_ENOMEM when the
 *    table is full (then nothing is recorded: the caller still owns data).
 *  - bv_store_attachment returns the data attached under key, or NULL.
 * Call both from one thread at a time. */
#define BV_STORE_ATTACHMENTS 8
typedef void (*bv_store_detach_fn)(void *data);
int bv_store_attach(bv_store *s, const void *key, void *data, bv_store_detach_fn detach,
                    bv_diag *d);
void *bv_store_attachment(const bv_store *s, const void *key);
int bv_store_size(const bv_store *s);
/* The transport the store uses (never AUTO), the number of nodes its ranks
 * run on (distinct MPI_COMM_TYPE_SHARED groups), and why the transport was
 * chosen ("asked", "one node", "2 nodes", "windows failed"). */
bv_transport bv_store_transport(const bv_store *s);
int bv_store_nodes(const bv_store *s);
const char *bv_store_transport_why(const bv_store *s);
/* Rank that owns brick id. */
int bv_store_owner(const bv_store *s, uint64_t id);
/* 1 when brick id's owner's range is in this rank's mapping (the rank itself,
 * or with share_node a rank on its node): its payload is never fetched. */
int bv_store_mapped(const bv_store *s, uint64_t id);
/* 1 when every rank's range is in this rank's mapping (one rank, or ranks
 * on one node with share_node): no brick is ever fetched. */
int bv_store_maps_all(const bv_store *s);
/* Whether the store was opened with share_node. */
int bv_store_shares_node(const bv_store *s);
/* This rank's Morton range [first, last) of positions in bv_file_morton_order,
 * and the file range it maps (len 0 when it maps nothing). */
void bv_store_local(const bv_store *s, uint64_t *first, uint64_t *last, uint64_t *map_off,
                    uint64_t *map_len);

/* With the request/reply transport: asks every other rank's helper thread
 * for an empty brick range at once and returns the lowest rank that has not
 * answered within timeout_s (a node lost, or its link), or -1 when all did
 * (or the transport is RMA). For a watchdog that is about to end the job:
 * the requests of a rank that did not answer are left in flight.
 * Thread-safe; not collective. */
int bv_store_silent_rank(bv_store *s, double timeout_s);

/* Pins brick id and fills view. Thread-safe. */
int bv_store_acquire(bv_store *s, uint64_t id, bv_brick_view *view, bv_diag *d);
/* The value of voxel ijk (x, y, z) of the store's level (NaN where it is
 * missing), its brick acquired and released. Thread-safe, not collective. */
int bv_store_voxel(bv_store *s, const uint64_t ijk[3], double *value, bv_diag *d);
/* Unpins a view from bv_store_acquire. Thread-safe. */
void bv_store_release(bv_store *s, bv_brick_view *view);
/* Starts fetching the listed bricks without waiting (a hint: bricks that are
 * local, constant, cached, or for which no free slot exists are skipped).
 * A prefetched brick is not evicted until it has been acquired once or
 * bv_store_unreserve lists it, so prefetching never makes the same brick
 * travel twice. Returns the number of fetches started. Thread-safe. */
int bv_store_prefetch(bv_store *s, const uint64_t *ids, size_t n);
/* A step change that moves only what changed: copies into dst's cache the
 * decoded bricks src's cache holds whose payload dst's file stores at the
 * same place (an unchanged brick of a series, stored once and referenced;
 * store/FORMAT.md, "Time steps"), level by level, as far as dst's budget
 * goes. src and dst: stores of two steps of one file, same options. Local
 * (no rank waits for another). Returns the bricks taken over. */
uint64_t bv_store_adopt(bv_store *dst, bv_store *src);
/* While cur's step plays, the next step's changed bricks ahead: starts
 * fetching (bv_store_prefetch) into next the bricks cur's cache holds whose
 * payload next's file stores elsewhere (they changed), at level 0. Their
 * ids go to *ids (malloc'd, *n of them; bv_store_unreserve them once the
 * frame that needs them has rendered, then free). Local. Returns the
 * fetches started. */
int bv_store_prefetch_changed(bv_store *next, bv_store *cur, uint64_t **ids, size_t *n);
/* Lets prefetched bricks that were never acquired be evicted again. */
void bv_store_unreserve(bv_store *s, const uint64_t *ids, size_t n);

void bv_store_get_counters(bv_store *s, bv_store_counters *c);
void bv_store_reset_counters(bv_store *s);
/* The counters as a JSON object (malloc'd string; NULL when out of memory). */
char *bv_store_counters_json(const bv_store_counters *c, int rank);

#ifdef __cplusplus
}
#endif

#endif /* BV_STORE_H */
