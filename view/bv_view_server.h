/* bv_view_server.h - the viewer's HTTP and WebSocket endpoint (rank 0),
 * on libwebsockets, in a thread of its own.
 *
 * Serves the page (compiled in from view/page/) at "/" and a WebSocket at
 * "/ws". Every request needs ?token=T (403 without it); an upgrade from a
 * page of another origin is refused. Text messages are checked and applied
 * to the server's current scene (bv_view_msg.h) as they arrive, each
 * accepted one bumping a generation counter; a refused one is answered
 * {"error": "..."}. Frames go out as the newest one per client: a client
 * that reads slowly (or not at all) skips frames, and never holds up the
 * caller, whose posting only swaps a buffer under a lock. */
#ifndef BV_VIEW_SERVER_H
#define BV_VIEW_SERVER_H

#include <stddef.h>
#include <stdint.h>

#include "bv_error.h"
#include "bv_scene.h"

typedef struct bv_view_server bv_view_server;

typedef struct bv_view_server_opts {
  const char *addr;  /* the interface to bind (numeric IPv4) */
  int port;          /* 0: any free port (bv_view_server_port says which) */
  const char *token; /* required of every request */
  int max_clients;   /* WebSocket clients at once; more are told so and closed */
  const char *hello; /* JSON object sent to each client first (the volume, the ranks) */
  uint32_t steps;    /* the store's time steps: a scene's time must lie in 0 .. steps - 1 */
  double dims[3];    /* level 0's: a cursor or a probe must lie inside */
} bv_view_server_opts;

/* Starts serving doc (copied: the server's current scene). */
int bv_view_server_start(const bv_view_server_opts *o, const bv_scene_doc *doc,
                         bv_view_server **out, bv_diag *d);
int bv_view_server_port(const bv_view_server *s);
/* The generation of the current scene: 0 at start, +1 per accepted message. */
uint64_t bv_view_server_gen(const bv_view_server *s);
/* Where the generation lives, for an MPI window over it (8 bytes). */
void bv_view_server_set_gen_mirror(bv_view_server *s, volatile uint64_t *mirror);
/* The current scene and its generation; *gen3 (may be NULL): the
 * generation of the last change the 3-D view shows (the slice views'
 * layout, cursor, zoom and window aside). */
uint64_t bv_view_server_scene(bv_view_server *s, bv_scene_doc *doc, uint64_t *gen3);
/* The point the newest probe message asked about (1), once; 0 when none
 * came since. */
int bv_view_server_take_probe(bv_view_server *s, double p[3]);
/* Sends text (a probe's answer) to every client; the server copies it. */
int bv_view_server_reply(bv_view_server *s, const char *text);
/* Waits up to ms milliseconds for a generation other than seen (or a
 * probe); returns the current one. */
uint64_t bv_view_server_wait(bv_view_server *s, uint64_t seen, int ms);
/* Publishes a frame of view slot (0: the 3-D view; 1, 2, 3: the slices
 * across x, y and z): its image (PNG or JPEG bytes) and its JSON text; the
 * server copies both. Each client gets each slot's newest frame, the
 * oldest of them first. */
#define BV_VIEW_SLOTS 4
int bv_view_server_post(bv_view_server *s, int slot, const uint8_t *img, size_t n,
                        const char *meta);
/* Clients connected now. */
int bv_view_server_clients(const bv_view_server *s);
/* Tells every client why the job ends (an error message before any other);
 * from any thread; the first call only. */
void bv_view_server_fatal(bv_view_server *s, const char *why);
void bv_view_server_stop(bv_view_server *s);

#endif
