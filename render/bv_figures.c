/* bv_figures.c - where a frame keeps its figures and its first error, added
 * to from every thread (count.lock). */
#include "bv_figures.h"

#include <math.h>

void bv__add_comm(frame *fr, double t) {
  pthread_mutex_lock(&fr->count.lock);
  fr->count.comm_s += t;
  pthread_mutex_unlock(&fr->count.lock);
}

void bv__add_busy(frame *fr, double t, double cpu) {
  pthread_mutex_lock(&fr->count.lock);
  fr->count.busy_s += t;
  fr->count.cpu_s += cpu;
  fr->count.tiles_end = fmax(fr->count.tiles_end, bv_now());
  pthread_mutex_unlock(&fr->count.lock);
}

void bv__frame_fail(frame *fr, int rc, const char *msg) {
  pthread_mutex_lock(&fr->count.lock);
  if (fr->sched.err == 0) {
    fr->sched.err = rc;
    bv_diag_set(&fr->sched.err_diag, rc, "%s", msg);
  }
  pthread_mutex_unlock(&fr->count.lock);
}
