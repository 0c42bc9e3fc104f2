/* bv_hostq.h - the stage in bv_hostq.c, for the stages above it (bv_frame_state.h: the state they
 * share). */
#ifndef BV_HOSTQ_H
#define BV_HOSTQ_H

#include "bv_frame_state.h"

/* bv_hostq.c: the host queue of the request/reply transport (sched.msg).
 * start: rank 0 starts the frame's server (BV_ENOMEM when it cannot);
 * finish: after the workers, the other ranks say how many tiles they sent
 * and rank 0 waits until every tile is in its image; next: another rank's
 * next tile after prev (-1: none left), with HOSTQ_AHEAD requests kept in
 * flight for the ones after it (a worker's a starts zeroed; it is idle
 * again once next returns -1);
 * send_tile: another rank's finished tile to rank 0, sent while the next
 * renders (the previous one's message completed first); flush: completes
 * a worker's last tile message before it ends. */
enum { HOSTQ_AHEAD = 2 };
typedef struct hostq_req { /* a request for a tile and its answer */
  MPI_Request r[2];
  uint64_t msg[3];
  int64_t reply[3]; /* tile or -1, stop, tiles rank 0 had not handed out */
} hostq_req;
typedef struct hostq_ask {  /* a worker's messages in flight */
  hostq_req q[HOSTQ_AHEAD]; /* requests for its next tiles, the oldest at head */
  unsigned head, pending;
  int64_t left;        /* the last answer's tiles not handed out */
  MPI_Request sreq;    /* its last finished tile, on its way to rank 0 */
  unsigned char *sbuf; /* (NULL: none) */
} hostq_ask;
int bv__hostq_start(frame *fr);
void bv__hostq_finish(frame *fr);
int64_t bv__hostq_next(frame *fr, hostq_ask *a, int64_t prev);
void bv__hostq_send_tile(frame *fr, hostq_ask *a, uint32_t tile);
void bv__hostq_flush(frame *fr, hostq_ask *a);

#endif /* BV_HOSTQ_H */
