/* bv_view_server.c - the viewer's endpoint on libwebsockets (see the header). */
#define _GNU_SOURCE
#include "bv_view_server.h"

#include <cjson/cJSON.h>
#include <libwebsockets.h>
#include <pthread.h>
#include <stdatomic.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bv_view_msg.h"
#include "bv_view_page.h"

enum { OUTQ = 8 }; /* text messages waiting per client (errors); more are dropped */

/* One shared frame: LWS_PRE bytes of room, then the bytes. */
typedef struct blob {
  unsigned char *p;
  size_t n;
} blob;

typedef struct session {
  struct lws *wsi;
  int refused; /* over the client limit: told so, then closed */
  int hello_sent;
  int fatal_sent;
  uint64_t sent[BV_VIEW_SLOTS]; /* the last frame sent in each slot (its number) */
  uint64_t replied;             /* the last probe answer sent */
  blob meta;                    /* the text that follows the image just sent */
  blob q[OUTQ];                 /* text messages to send */
  int nq;
  char *rx; /* the message being received */
  size_t rxn;
  int rx_over; /* it grew past the limit: dropped to its end */
} session;

typedef struct http_session { /* one page request */
  const bv_view_asset *asset;
  int status;
} http_session;

struct bv_view_server {
  struct lws_context *ctx;
  pthread_t thread;
  _Atomic int quit;
  int port;
  char token[128];
  int max_clients;
  uint32_t steps;
  char *hello;
  pthread_mutex_t lock; /* everything below */
  pthread_cond_t changed;
  bv_scene_doc doc;
  _Atomic uint64_t gen;
  volatile uint64_t *mirror;
  blob img[BV_VIEW_SLOTS], meta[BV_VIEW_SLOTS]; /* each view's newest frame */
  uint64_t frame_no[BV_VIEW_SLOTS];             /* its number (0: none yet) */
  uint64_t posted;                              /* frames posted, in every slot */
  uint64_t gen3;   /* the generation of the last change the 3-D view shows */
  double probe[3]; /* a point asked about (bv_view_server_take_probe) */
  int probe_on;
  blob reply; /* the newest probe's answer, to every client */
  uint64_t reply_no;
  double dims[3]; /* level 0's: where cursor and probes may lie */
  _Atomic int nclients;
  char fatal[512]; /* why the job ends (bv_view_server_fatal) */
  _Atomic int fatal_on;
};

static blob blob_make(const void *p, size_t n) {
  blob b = {malloc(LWS_PRE + n + 1), n};
  if (b.p == NULL) return (blob){NULL, 0};
  memcpy(b.p + LWS_PRE, p, n);
  b.p[LWS_PRE + n] = 0;
  return b;
}

static void queue_text(session *ss, const char *txt) {
  if (ss->nq >= OUTQ) return; /* a client that does not read loses errors, not memory */
  blob b = blob_make(txt, strlen(txt));
  if (b.p != NULL) ss->q[ss->nq++] = b;
  lws_callback_on_writable(ss->wsi);
}

static void queue_error(session *ss, const char *msg) {
  cJSON *o = cJSON_CreateObject();
  cJSON_AddStringToObject(o, "error", msg);
  char *t = cJSON_PrintUnformatted(o);
  cJSON_Delete(o);
  if (t) queue_text(ss, t);
  free(t);
}

static int same_secret(const char *v, const char *token) {
  const size_t n = strlen(token);
  if (strlen(v) != n) return 0;
  unsigned diff = 0; /* constant time */
  for (size_t i = 0; i < n; i++) diff |= (unsigned char)v[i] ^ (unsigned char)token[i];
  return diff == 0;
}

/* The token, from ?token=T or, for the page's own files, the cookie the
 * page's request set (HttpOnly, SameSite=Strict). *from_query: it came in
 * the URL. */
static int token_ok(struct lws *wsi, const bv_view_server *s, int *from_query) {
  char buf[256];
  const char *v = lws_get_urlarg_by_name(wsi, "token=", buf, sizeof buf);
  if (from_query) *from_query = v != NULL;
  if (v != NULL) return same_secret(v, s->token);
  size_t n = sizeof buf;
  if (lws_http_cookie_get(wsi, "bv_token", buf, &n) != 0) return 0;
  return same_secret(buf, s->token);
}

/* A browser sends Origin; it must be the page's own (http://HOST). Clients
 * that send none (scripts) are not browsers a page could hijack. */
static int origin_ok(struct lws *wsi) {
  char origin[256], host[256], want[300];
  if (lws_hdr_total_length(wsi, WSI_TOKEN_ORIGIN) <= 0) return 1;
  if (lws_hdr_copy(wsi, origin, sizeof origin, WSI_TOKEN_ORIGIN) < 0) return 0;
  if (lws_hdr_copy(wsi, host, sizeof host, WSI_TOKEN_HOST) <= 0) return 0;
  snprintf(want, sizeof want, "http://%s", host);
  return strcmp(origin, want) == 0;
}

/* A closed client's buffers (its state is lws's memory, freed by lws). */
static void session_free(session *ss) {
  for (int i = 0; i < ss->nq; i++) free(ss->q[i].p);
  free(ss->meta.p);
  free(ss->rx);
  ss->nq = 0;
  ss->meta.p = NULL;
  ss->rx = NULL;
}

static int send_text(struct lws *wsi, blob *b) {
  int n = lws_write(wsi, b->p + LWS_PRE, b->n, LWS_WRITE_TEXT);
  free(b->p);
  b->p = NULL;
  return n < 0 ? -1 : 0;
}

/* Whether b differs from a in anything the 3-D view shows (the slice
 * views' own fields aside). */
static int view3d_differs(const bv_scene_doc *a, const bv_scene_doc *b) {
  bv_scene_doc *x = malloc(sizeof *x);
  if (x == NULL) return 1;
  *x = *b;
  x->layout = a->layout, x->cursor_set = a->cursor_set;
  memcpy(x->cursor, a->cursor, sizeof x->cursor);
  x->sc.slice.zoom = a->sc.slice.zoom, x->sc.slice.window_set = a->sc.slice.window_set;
  memcpy(x->sc.slice.window, a->sc.slice.window, sizeof x->sc.slice.window);
  const int r = memcmp(a, x, sizeof *x) != 0;
  free(x);
  return r;
}

/* A point inside the volume (voxels of level 0, to the voxels' outer faces). */
static int check_point(const bv_view_server *s, const char *what, const double p[3], bv_diag *d) {
  for (int a = 0; a < 3; a++)
    if (!(p[a] >= -0.5 && p[a] <= s->dims[a] - 0.5))
      return bv_diag_set(d, BV_EINVAL, "%s %g,%g,%g: outside the volume (0 .. %g, %g, %g)", what,
                         p[0], p[1], p[2], s->dims[0] - 1, s->dims[1] - 1, s->dims[2] - 1);
  return 0;
}

/* A whole text message from a client. */
static void on_message(bv_view_server *s, session *ss) {
  bv_diag d = {0};
  double probe[3];
  int is_probe = 0;
  pthread_mutex_lock(&s->lock);
  bv_scene_doc next = s->doc;
  int rc = bv_view_message(ss->rx, ss->rxn, &next, probe, &is_probe, &d);
  if (rc == 0 && next.sc.time > s->steps - 1.0)
    rc = bv_diag_set(&d, BV_EINVAL, "time %g: the store holds time steps 0 .. %u", next.sc.time,
                     s->steps - 1);
  if (rc == 0 && next.cursor_set) rc = check_point(s, "cursor", next.cursor, &d);
  if (rc == 0 && is_probe) rc = check_point(s, "probe", probe, &d);
  if (rc == 0 && is_probe) {
    memcpy(s->probe, probe, sizeof probe);
    s->probe_on = 1;
    pthread_cond_broadcast(&s->changed);
  } else if (rc == 0) {
    if (view3d_differs(&s->doc, &next)) s->gen3 = s->gen + 1;
    s->doc = next;
    const uint64_t g = atomic_fetch_add(&s->gen, 1) + 1;
    if (s->mirror) *s->mirror = g;
    pthread_cond_broadcast(&s->changed);
  }
  pthread_mutex_unlock(&s->lock);
  if (rc != 0) queue_error(ss, d.msg);
}

/* A new connection: a session, or a refusal when the server is full. */
static int ws_established(struct lws *wsi, bv_view_server *s, session *ss) {
  memset(ss, 0, sizeof *ss);
  ss->wsi = wsi;
  if (atomic_fetch_add(&s->nclients, 1) >= s->max_clients) {
    char m[96];
    snprintf(m, sizeof m, "too many viewers: this server takes %d at once", s->max_clients);
    ss->refused = 1;
    queue_error(ss, m);
  }
  lws_callback_on_writable(wsi);
  return 0;
}

/* A fragment of a message: gathered up to the limit, handled once whole. */
static int ws_receive(struct lws *wsi, bv_view_server *s, session *ss, const void *in, size_t len) {
  if (ss->refused) return 0;
  if (lws_frame_is_binary(wsi)) {
    if (lws_is_final_fragment(wsi))
      queue_error(ss, "binary messages are not understood (send JSON text)");
    return 0;
  }
  if (!ss->rx_over && ss->rxn + len > BV_VIEW_MSG_MAX) ss->rx_over = 1;
  if (!ss->rx_over) {
    char *p = realloc(ss->rx, ss->rxn + len + 1);
    if (p == NULL) {
      ss->rx_over = 1;
    } else {
      ss->rx = p;
      memcpy(ss->rx + ss->rxn, in, len);
      ss->rxn += len;
    }
  }
  if (!lws_is_final_fragment(wsi) || lws_remaining_packet_payload(wsi) > 0) return 0;
  if (ss->rx_over) {
    char m[96];
    snprintf(m, sizeof m, "message over the %u-byte limit", BV_VIEW_MSG_MAX);
    queue_error(ss, m);
  } else {
    on_message(s, ss);
  }
  free(ss->rx);
  ss->rx = NULL;
  ss->rxn = 0;
  ss->rx_over = 0;
  return 0;
}

/* The greeting: what the server shows and the scene as it is. */
static int send_hello(struct lws *wsi, bv_view_server *s, session *ss) {
  ss->hello_sent = 1;
  pthread_mutex_lock(&s->lock);
  char *doc = bv_scene_doc_json(&s->doc);
  pthread_mutex_unlock(&s->lock);
  size_t n = strlen(s->hello) + (doc ? strlen(doc) : 4) + 32;
  char *t = malloc(n);
  if (t) snprintf(t, n, "{\"hello\":%s,\"scene\":%s}", s->hello, doc ? doc : "null");
  free(doc);
  blob b = t ? blob_make(t, strlen(t)) : (blob){NULL, 0};
  free(t);
  if (b.p && send_text(wsi, &b)) return -1;
  lws_callback_on_writable(wsi);
  return 0;
}

/* The socket can take more: a fatal message first, then errors in order,
 * the greeting, an image's text, then the newest image. */
static int ws_writeable(struct lws *wsi, bv_view_server *s, session *ss) {
  if (atomic_load(&s->fatal_on) && !ss->fatal_sent) { /* before anything else */
    ss->fatal_sent = 1;
    while (ss->nq > 0) free(ss->q[--ss->nq].p);
    queue_error(ss, s->fatal);
  }
  if (ss->nq > 0) {
    blob b = ss->q[0];
    memmove(ss->q, ss->q + 1, sizeof ss->q[0] * (size_t)(ss->nq - 1));
    ss->nq--;
    if (send_text(wsi, &b)) return -1;
    lws_callback_on_writable(wsi);
    return 0;
  }
  if (ss->refused) return -1; /* told; now closed */
  if (!ss->hello_sent) return send_hello(wsi, s, ss);
  if (ss->meta.p) { /* the text that goes with the image just sent */
    if (send_text(wsi, &ss->meta)) return -1;
    lws_callback_on_writable(wsi);
    return 0;
  }
  pthread_mutex_lock(&s->lock);
  int rc = 0, k = -1;                            /* the slot whose unsent frame is oldest */
  if (s->reply.p && s->reply_no > ss->replied) { /* a probe's answer first: it is small */
    ss->replied = s->reply_no;
    rc = lws_write(wsi, s->reply.p + LWS_PRE, s->reply.n, LWS_WRITE_TEXT) < 0;
    lws_callback_on_writable(wsi);
    pthread_mutex_unlock(&s->lock);
    return rc ? -1 : 0;
  }
  for (int i = 0; i < BV_VIEW_SLOTS; i++)
    if (s->img[i].p && s->frame_no[i] > ss->sent[i] && (k < 0 || s->frame_no[i] < s->frame_no[k]))
      k = i;
  if (k >= 0) {
    ss->sent[k] = s->frame_no[k];
    ss->meta = blob_make(s->meta[k].p + LWS_PRE, s->meta[k].n);
    rc = lws_write(wsi, s->img[k].p + LWS_PRE, s->img[k].n, LWS_WRITE_BINARY) < 0;
    lws_callback_on_writable(wsi);
  }
  pthread_mutex_unlock(&s->lock);
  return rc ? -1 : 0;
}

static int cb_ws(struct lws *wsi, bv_view_server *s, session *ss, enum lws_callback_reasons reason,
                 void *in, size_t len) {
  switch (reason) {
  case LWS_CALLBACK_ESTABLISHED: return ws_established(wsi, s, ss);
  case LWS_CALLBACK_CLOSED: /* also for upgrades refused before they were established */
    if (ss->wsi != wsi) return 0;
    session_free(ss);
    ss->wsi = NULL;
    atomic_fetch_sub(&s->nclients, 1);
    return 0;
  case LWS_CALLBACK_RECEIVE: return ws_receive(wsi, s, ss, in, len);
  case LWS_CALLBACK_SERVER_WRITEABLE: return ws_writeable(wsi, s, ss);
  default: return 0;
  }
}

static int http_reply(struct lws *wsi, const bv_view_server *s, int set_cookie, const char *type,
                      size_t n) {
  unsigned char buf[LWS_PRE + 1024], *start = buf + LWS_PRE, *p = start, *end = buf + sizeof buf;
  char cookie[200];
  if (lws_add_http_common_headers(wsi, HTTP_STATUS_OK, type, n, &p, end)) return 1;
  if (lws_add_http_header_by_name(wsi, (const unsigned char *)"cache-control:",
                                  (const unsigned char *)"no-store", 8, &p, end))
    return 1;
  if (lws_add_http_header_by_name(wsi, (const unsigned char *)"x-content-type-options:",
                                  (const unsigned char *)"nosniff", 7, &p, end))
    return 1;
  if (set_cookie) { /* the page's own files and socket then need no token in their URLs */
    const int cn =
        snprintf(cookie, sizeof cookie, "bv_token=%s; HttpOnly; SameSite=Strict; Path=/", s->token);
    if (lws_add_http_header_by_name(
            wsi, (const unsigned char *)"set-cookie:", (const unsigned char *)cookie, cn, &p, end))
      return 1;
  }
  if (lws_finalize_write_http_header(wsi, start, &p, end)) return 1;
  lws_callback_on_writable(wsi);
  return 0;
}

static const struct lws_protocols protocols[];

static int callback(struct lws *wsi, enum lws_callback_reasons reason, void *user, void *in,
                    size_t len) {
  struct lws_vhost *vh = lws_get_vhost(wsi);
  bv_view_server *s = vh ? lws_vhost_user(vh) : NULL;
  switch (reason) {
  case LWS_CALLBACK_EVENT_WAIT_CANCELLED: /* a frame was posted */
    if (s) lws_callback_on_writable_all_protocol(s->ctx, &protocols[0]);
    return 0;
  case LWS_CALLBACK_FILTER_PROTOCOL_CONNECTION: {
    char uri[64];
    if (lws_hdr_copy(wsi, uri, sizeof uri, WSI_TOKEN_GET_URI) < 0 || strcmp(uri, "/ws") != 0)
      return 1;
    if (!token_ok(wsi, s, NULL) || !origin_ok(wsi)) {
      lws_return_http_status(wsi, HTTP_STATUS_FORBIDDEN, "forbidden");
      return 1;
    }
    return 0;
  }
  case LWS_CALLBACK_HTTP: {
    http_session *hs = user;
    const char *uri = in ? in : "/";
    hs->asset = NULL;
    int from_query = 0;
    if (!token_ok(wsi, s, &from_query)) {
      lws_return_http_status(wsi, HTTP_STATUS_FORBIDDEN, "a valid token is needed");
      return lws_http_transaction_completed(wsi) ? -1 : 0;
    }
    hs->asset = bv_view_asset_find(uri);
    if (hs->asset == NULL) {
      lws_return_http_status(wsi, HTTP_STATUS_NOT_FOUND, NULL);
      return lws_http_transaction_completed(wsi) ? -1 : 0;
    }
    return http_reply(wsi, s, from_query, hs->asset->type, hs->asset->size) ? -1 : 0;
  }
  case LWS_CALLBACK_HTTP_WRITEABLE: {
    http_session *hs = user;
    if (hs == NULL || hs->asset == NULL) return -1;
    unsigned char *b = malloc(LWS_PRE + hs->asset->size);
    if (b == NULL) return -1;
    memcpy(b + LWS_PRE, hs->asset->data, hs->asset->size);
    int n = lws_write(wsi, b + LWS_PRE, hs->asset->size, LWS_WRITE_HTTP_FINAL);
    free(b);
    hs->asset = NULL;
    if (n < 0) return -1;
    return lws_http_transaction_completed(wsi) ? -1 : 0;
  }
  default: break;
  }
  if (s == NULL || lws_get_protocol(wsi) == NULL) return 0;
  if (reason == LWS_CALLBACK_ESTABLISHED || reason == LWS_CALLBACK_CLOSED ||
      reason == LWS_CALLBACK_RECEIVE || reason == LWS_CALLBACK_SERVER_WRITEABLE)
    return cb_ws(wsi, s, user, reason, in, len);
  return 0;
}

/* One protocol serves both the page (HTTP) and the socket: the per-session
 * room fits either. */
typedef union either_session {
  session ws;
  http_session http;
} either_session;

static const struct lws_protocols protocols[] = {
    {"brickvol", callback, sizeof(either_session), 65536, 0, NULL, 0},
    {NULL, NULL, 0, 0, 0, NULL, 0},
};

static void *service(void *p) {
  bv_view_server *s = p;
  while (!s->quit) lws_service(s->ctx, 0);
  return NULL;
}

int bv_view_server_start(const bv_view_server_opts *o, const bv_scene_doc *doc,
                         bv_view_server **out, bv_diag *d) {
  bv_view_server *s = calloc(1, sizeof *s);
  if (s == NULL) return bv_diag_set(d, BV_ENOMEM, "out of memory");
  snprintf(s->token, sizeof s->token, "%s", o->token);
  s->max_clients = o->max_clients > 0 ? o->max_clients : 4;
  s->steps = o->steps > 0 ? o->steps : 1;
  memcpy(s->dims, o->dims, sizeof s->dims);
  s->hello = strdup(o->hello ? o->hello : "{}");
  s->doc = *doc;
  pthread_mutex_init(&s->lock, NULL);
  pthread_cond_init(&s->changed, NULL);
  lws_set_log_level(LLL_ERR, NULL);
  struct lws_context_creation_info info;
  memset(&info, 0, sizeof info);
  info.port = o->port;
  info.iface = o->addr;
  info.protocols = protocols;
  info.user = s;
  info.options = LWS_SERVER_OPTION_DISABLE_IPV6 | LWS_SERVER_OPTION_EXPLICIT_VHOSTS;
  info.max_http_header_data = 4096;
  info.timeout_secs = 10;
  s->ctx = s->hello ? lws_create_context(&info) : NULL;
  struct lws_vhost *vh = s->ctx ? lws_create_vhost(s->ctx, &info) : NULL;
  if (vh == NULL) {
    if (s->ctx) lws_context_destroy(s->ctx);
    free(s->hello);
    free(s);
    return bv_diag_set(d, BV_EIO,
                       "--serve %s:%d: cannot listen there (in use, or not this machine's address)",
                       o->addr, o->port);
  }
  s->port = lws_get_vhost_listen_port(vh);
  if (pthread_create(&s->thread, NULL, service, s) != 0) {
    lws_context_destroy(s->ctx);
    free(s->hello);
    free(s);
    return bv_diag_set(d, BV_ENOMEM, "cannot start the server thread");
  }
  *out = s;
  return 0;
}

int bv_view_server_port(const bv_view_server *s) { return s->port; }
uint64_t bv_view_server_gen(const bv_view_server *s) { return atomic_load(&s->gen); }
int bv_view_server_clients(const bv_view_server *s) { return atomic_load(&s->nclients); }

void bv_view_server_set_gen_mirror(bv_view_server *s, volatile uint64_t *mirror) {
  pthread_mutex_lock(&s->lock);
  s->mirror = mirror;
  if (mirror) *mirror = s->gen;
  pthread_mutex_unlock(&s->lock);
}

uint64_t bv_view_server_scene(bv_view_server *s, bv_scene_doc *doc, uint64_t *gen3) {
  pthread_mutex_lock(&s->lock);
  *doc = s->doc;
  const uint64_t g = s->gen;
  if (gen3) *gen3 = s->gen3;
  pthread_mutex_unlock(&s->lock);
  return g;
}

uint64_t bv_view_server_wait(bv_view_server *s, uint64_t seen, int ms) {
  struct timespec t;
  clock_gettime(CLOCK_REALTIME, &t);
  t.tv_nsec += (long)ms * 1000000L;
  t.tv_sec += t.tv_nsec / 1000000000L;
  t.tv_nsec %= 1000000000L;
  pthread_mutex_lock(&s->lock);
  while (s->gen == seen && !s->probe_on && pthread_cond_timedwait(&s->changed, &s->lock, &t) == 0) {
  }
  const uint64_t g = s->gen;
  pthread_mutex_unlock(&s->lock);
  return g;
}

int bv_view_server_post(bv_view_server *s, int slot, const uint8_t *img, size_t n,
                        const char *meta) {
  if (slot < 0 || slot >= BV_VIEW_SLOTS) return BV_EINVAL;
  blob bi = blob_make(img, n), bm = blob_make(meta, strlen(meta));
  if (bi.p == NULL || bm.p == NULL) {
    free(bi.p);
    free(bm.p);
    return BV_ENOMEM;
  }
  pthread_mutex_lock(&s->lock);
  free(s->img[slot].p);
  free(s->meta[slot].p);
  s->img[slot] = bi;
  s->meta[slot] = bm;
  s->frame_no[slot] = ++s->posted;
  pthread_mutex_unlock(&s->lock);
  lws_cancel_service(s->ctx);
  return 0;
}

int bv_view_server_take_probe(bv_view_server *s, double p[3]) {
  pthread_mutex_lock(&s->lock);
  const int on = s->probe_on;
  if (on) memcpy(p, s->probe, sizeof s->probe);
  s->probe_on = 0;
  pthread_mutex_unlock(&s->lock);
  return on;
}

int bv_view_server_reply(bv_view_server *s, const char *text) {
  blob b = blob_make(text, strlen(text));
  if (b.p == NULL) return BV_ENOMEM;
  pthread_mutex_lock(&s->lock);
  free(s->reply.p);
  s->reply = b;
  s->reply_no++;
  pthread_mutex_unlock(&s->lock);
  lws_cancel_service(s->ctx);
  return 0;
}

void bv_view_server_fatal(bv_view_server *s, const char *why) {
  if (s == NULL || atomic_load(&s->fatal_on)) return;
  snprintf(s->fatal, sizeof s->fatal, "%s", why);
  atomic_store(&s->fatal_on, 1);
  lws_cancel_service(s->ctx);
}

void bv_view_server_stop(bv_view_server *s) {
  if (s == NULL) return;
  s->quit = 1;
  lws_cancel_service(s->ctx);
  pthread_join(s->thread, NULL);
  lws_context_destroy(s->ctx);
  for (int i = 0; i < BV_VIEW_SLOTS; i++) {
    free(s->img[i].p);
    free(s->meta[i].p);
  }
  free(s->reply.p);
  free(s->hello);
  pthread_mutex_destroy(&s->lock);
  pthread_cond_destroy(&s->changed);
  free(s);
}
