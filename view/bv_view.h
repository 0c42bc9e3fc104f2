/* bv_view.h - the interactive host of the paper's section 6, as a web
 * viewer: rank 0 serves the page and its WebSocket (bv_view_server.h),
 * broadcasts every new scene to all ranks, and every rank renders it with
 * the usual tiles, counter and cache.
 *
 * Progressive refinement: a new scene is first rendered as an interactive
 * frame (the "fast" preset, the image scaled down to fit a frame-time
 * budget that follows the measured times, sent as JPEG); once no newer
 * scene has come, the same view is rendered at its own quality and size and
 * sent as PNG (lossless: the pixels brickrender writes for that scene). A
 * newer scene abandons a refining frame within one tile's time on every
 * rank, and an interactive one that overruns twice its budget (the next
 * one then smaller), unless it is already at the smallest scale (1/8). */
#ifndef BV_VIEW_H
#define BV_VIEW_H

#include "bv_error.h"
#include "bv_scene.h"
#include "bv_store.h"

typedef struct bv_view_opts {
  const char *addr;  /* numeric IPv4 address to bind: 127.0.0.1 unless asked */
  int port;          /* 0: any free port */
  const char *token; /* NULL: a random one */
  int max_clients;   /* 0: 4 */
  double budget_s;   /* an interactive frame's target time (0: 1/20 s) */
  const char *name;  /* the store's name, for the page */
  int no_keep;       /* a step change fetches every brick anew (brickrender --no-step-reuse) */
  int no_ahead;      /* playing opens no step ahead (--no-step-ahead) */
} bv_view_opts;

/* Serves until SIGINT or SIGTERM reaches any rank; collective. Prints the
 * URL to open on rank 0's stdout. 0 on a clean stop. */
int bv_view_run(bv_store *s, const bv_scene_doc *doc, const bv_view_opts *o, bv_diag *d);

/* Tells the clients of the viewer this process serves (if any) why the
 * job ends, and gives the message half a second to leave; from any thread. */
void bv_view_tell_clients(const char *why);

#endif
