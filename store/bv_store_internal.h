/* bv_store_internal.h - the store's state, shared with the fetch transports. */
#ifndef BV_STORE_INTERNAL_H
#define BV_STORE_INTERNAL_H

#include <pthread.h>

#include "bv_par.h"
#include "bv_store.h"

/* One outstanding transfer. */
typedef struct bv_fetch_req {
  MPI_Request r[2];
  int n;
  uint64_t msg[3]; /* request/reply transport: the request message */
  size_t bytes;
} bv_fetch_req;

/* A fetch transport (see bv_fetch_rma.c, bv_fetch_rr.c). */
typedef struct bv_fetch_ops {
  const char *name;
  /* Collective; after every rank has mapped its range. */
  int (*init)(bv_store *s, bv_diag *d);
  /* Starts copying n bytes at displacement disp of owner's range into dst. */
  int (*start)(bv_store *s, int owner, uint64_t disp, size_t n, void *dst, bv_fetch_req *req);
  /* Waits for req; returns 0 or a negative code. */
  int (*wait)(bv_store *s, bv_fetch_req *req);
  /* Collective. */
  void (*fini)(bv_store *s);
} bv_fetch_ops;

extern const bv_fetch_ops bv__fetch_rma_ops;
extern const bv_fetch_ops bv__fetch_rr_ops;

enum { SLOT_FREE = 0, SLOT_LOADING, SLOT_READY, SLOT_FAILED };

typedef struct bv_slot {
  int64_t id; /* -1 when free */
  int state;
  int pins;
  int ref;      /* CLOCK reference bit */
  int overflow; /* beyond the budget: freed when unpinned */
  int pending;  /* a prefetch request is in flight, nobody completes it yet */
  int reserved; /* prefetched and not yet acquired: not evicted */
  int err;
  bv_fetch_req req;
  unsigned char *data;   /* decoded brick */
  unsigned char *stored; /* compressed payload fetched from a remote owner */
} bv_slot;

struct bv_store {
  const bv_file *f;    /* the level of detail the store serves (level 0 unless asked) */
  bv_file *top;        /* the file (step 0's level 0), which owns base and f; NULL when shared */
  const bv_file *base; /* the step's level 0 */
  const bv_file *top_shared;           /* a level's store: the level 0 store's top */
  int base_shared;                     /* top belongs to the store of level 0 (a level's store) */
  struct bv_store *sub[BV_MAX_LEVELS]; /* all_levels: the stores of levels 1 .. (NULL: none) */
  MPI_Comm comm;
  int rank, size;
  bv_store_options opt;
  const bv_fetch_ops *ops;
  int nnodes;      /* nodes the ranks run on */
  const char *why; /* why opt.transport (resolved) was chosen */
  int asked_auto;  /* opened with BV_TRANSPORT_AUTO */
  char why_buf[32];
  size_t brick_bytes, max_stored;

  int32_t *owner;           /* per brick id */
  _Atomic uint8_t *checked; /* per brick: owned uncompressed payload hashed (1 ok, 2 bad) */
  struct {
    const void *key;
    void *data;
    bv_store_detach_fn detach;
  } att[BV_STORE_ATTACHMENTS]; /* bv_store_attach, in the order attached */
  int natt;
  uint64_t *first;     /* per rank: first Morton position; first[size] = nbricks */
  uint64_t *map_start; /* per rank: file offset of its range */
  uint64_t *map_len;   /* per rank */
  unsigned char *map;  /* this rank's range, at file offset map_start[rank], in its
                        * mapping (NULL when map_len is 0) */
  void *map_base;      /* the mapping: from map_lo, map_start rounded down to BV_MAP_ALIGN
                        * (with share_node, the lowest of the node's ranks') */
  uint64_t map_lo;     /* the file offset at map_base */
  size_t map_bytes;    /* its length */
  uint8_t *near;       /* per rank: 1 where its range is in this rank's mapping (itself,
                        * and with share_node every rank on the node) */

  /* cache */
  pthread_mutex_t lock;
  pthread_cond_t cond;
  bv_slot *slots;
  int nslots;       /* within budget */
  int cap;          /* allocated (budget + overflow) */
  int hand;         /* CLOCK hand */
  int32_t *slot_of; /* per brick id, -1 if not cached */
  bv_store_counters c;

  /* transport state */
  MPI_Win win;
  int win_on;
  MPI_Comm rr_comm;
  pthread_t rr_thread;
  int rr_on;
  _Atomic unsigned rr_tag;

  /* bv_store_open_blend: a time blend_w of the way from blend_a's step to
   * blend_b's, its bricks made from theirs on a miss (bv_blend.c); comm,
   * transport and attachments are blend_a's. blend_file: the blended file,
   * owned by the store of the blend's own level (NULL for its levels'). */
  struct bv_store *blend_a, *blend_b;
  float blend_w;
  double blend_wd; /* blend_w as asked (bv_store_time) */
  bv_file *blend_file;
};

/* bv_store.c's pieces the blend's store uses. */
int bv__store_setup_cache(bv_store *s, const char *path, bv_diag *d);
void bv__store_free(bv_store *s);
/* Makes brick id of a blend's store into dst (bv_blend.c). */
int bv__blend_brick(bv_store *s, uint64_t id, void *dst, bv_diag *d);

#endif
