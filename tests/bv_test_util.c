/* bv_test_util.c - test helpers. */
#define _GNU_SOURCE
#include "bv_test_util.h"

#include <dirent.h>
#include <fcntl.h>
#include <ftw.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

extern char **environ;

char *tu_mkdtemp(void) {
  const char *t = getenv("TMPDIR");
  char *p;
  if (asprintf(&p, "%s/bvtest.XXXXXX", t ? t : "/tmp") < 0) return NULL;
  if (mkdtemp(p) == NULL) {
    free(p);
    return NULL;
  }
  return p;
}

static int rm_cb(const char *p, const struct stat *s, int f, struct FTW *w) {
  (void)s;
  (void)f;
  (void)w;
  return remove(p);
}

void tu_rmdir(char *dir) {
  if (dir == NULL) return;
  nftw(dir, rm_cb, 16, FTW_DEPTH | FTW_PHYS);
  free(dir);
}

char *tu_path(const char *dir, const char *name) {
  char *p;
  if (asprintf(&p, "%s/%s", dir, name) < 0) return NULL;
  return p;
}

int tu_count_files(const char *dir) {
  DIR *dp = opendir(dir);
  if (dp == NULL) return -1;
  int n = 0;
  for (struct dirent *e; (e = readdir(dp)) != NULL;)
    n += strcmp(e->d_name, ".") != 0 && strcmp(e->d_name, "..") != 0;
  closedir(dp);
  return n;
}

static uint64_t rng(uint64_t *s) {
  uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

tu_vol *tu_vol_new(const uint64_t dims[3], bv_type type, uint64_t seed) {
  tu_vol *v = calloc(1, sizeof *v);
  memcpy(v->dims, dims, sizeof v->dims);
  v->type = type;
  v->ts = bv_type_size(type);
  uint64_t n = dims[0] * dims[1] * dims[2];
  v->data = calloc(n, v->ts);
  uint64_t s = seed;
  for (uint64_t z = 0; z < dims[2]; z++)
    for (uint64_t y = 0; y < dims[1]; y++)
      for (uint64_t x = 0; x < dims[0]; x++) {
        uint64_t i = x + dims[0] * (y + dims[1] * z);
        uint64_t r = rng(&s);
        /* z in the upper third: zero (EMPTY bricks); a block of 7 (HOMOGENEOUS). */
        int zero = z * 3 >= dims[2] * 2 && dims[2] >= 3;
        int seven = x < 24 && y < 24 && z < 24 && !zero;
        switch (type) {
        case BV_TYPE_U8: ((uint8_t *)v->data)[i] = zero ? 0 : seven ? 7 : (uint8_t)r; break;
        case BV_TYPE_U16: ((uint16_t *)v->data)[i] = zero ? 0 : seven ? 7 : (uint16_t)r; break;
        case BV_TYPE_I16:
          ((int16_t *)v->data)[i] = zero ? 0 : seven ? 7 : (int16_t)(uint16_t)r;
          break;
        default:
          ((float *)v->data)[i] = zero ? 0.0f
                                  : seven
                                      ? 7.0f
                                      : (float)((double)(r >> 11) * 0x1.0p-53 * 2000.0 - 1000.0);
          break;
        }
      }
  return v;
}

void tu_vol_free(tu_vol *v) {
  if (v == NULL) return;
  free(v->data);
  free(v);
}

int tu_vol_slices(void *ctx, uint64_t z0, uint64_t nz, void *dst, bv_diag *d) {
  (void)d;
  tu_vol *v = ctx;
  size_t slice = (size_t)(v->dims[0] * v->dims[1] * v->ts);
  memcpy(dst, v->data + z0 * slice, slice * nz);
  return 0;
}

double tu_vol_at(const tu_vol *v, int64_t x, int64_t y, int64_t z) {
  int64_t c[3] = {x, y, z};
  for (int a = 0; a < 3; a++) {
    if (c[a] < 0) c[a] = 0;
    if (c[a] >= (int64_t)v->dims[a]) c[a] = (int64_t)v->dims[a] - 1;
  }
  uint64_t i = (uint64_t)c[0] + v->dims[0] * ((uint64_t)c[1] + v->dims[1] * (uint64_t)c[2]);
  switch (v->type) {
  case BV_TYPE_U8: return ((uint8_t *)v->data)[i];
  case BV_TYPE_U16: return ((uint16_t *)v->data)[i];
  case BV_TYPE_I16: return ((int16_t *)v->data)[i];
  default: return ((float *)v->data)[i];
  }
}

int tu_write_file(const char *path, const void *p, size_t n) {
  FILE *f = fopen(path, "wb");
  if (f == NULL) return -1;
  size_t w = fwrite(p, 1, n, f);
  return (fclose(f) == 0 && w == n) ? 0 : -1;
}

unsigned char *tu_read_file(const char *path, size_t *n) {
  FILE *f = fopen(path, "rb");
  if (f == NULL) return NULL;
  fseek(f, 0, SEEK_END);
  long sz = ftell(f);
  fseek(f, 0, SEEK_SET);
  unsigned char *p = malloc(sz > 0 ? (size_t)sz : 1);
  size_t r = fread(p, 1, (size_t)sz, f);
  fclose(f);
  if (r != (size_t)sz) {
    free(p);
    return NULL;
  }
  *n = (size_t)sz;
  return p;
}

int tu_file_exists(const char *path) {
  struct stat st;
  return stat(path, &st) == 0;
}

int tu_dir_entries(const char *dir) {
  DIR *d = opendir(dir);
  if (d == NULL) return -1;
  int n = 0;
  struct dirent *e;
  while ((e = readdir(d)) != NULL)
    if (strcmp(e->d_name, ".") && strcmp(e->d_name, "..")) n++;
  closedir(d);
  return n;
}

int tu_run(char *const argv[], char **out) {
  char tmpl[] = "/tmp/bvrun.XXXXXX";
  int fd = mkstemp(tmpl);
  if (fd < 0) return -1;
  unlink(tmpl);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, fd, 1);
  posix_spawn_file_actions_adddup2(&fa, fd, 2);
  pid_t pid;
  int rc = posix_spawn(&pid, argv[0], &fa, NULL, argv, environ);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0) {
    close(fd);
    return -1;
  }
  int st;
  waitpid(pid, &st, 0);
  if (out != NULL) {
    off_t n = lseek(fd, 0, SEEK_END);
    *out = calloc((size_t)n + 1, 1);
    pread(fd, *out, (size_t)n, 0);
  }
  close(fd);
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}
