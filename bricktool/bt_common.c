/* bt_common.c - what bricktool's commands share (bt.h): messages, option
 * errors, and the importers, modules loaded on first use. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <getopt.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <strings.h>
#include <unistd.h>

#include "bt.h"

const char *cmd_name = "bricktool";

int fail(const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  fprintf(stderr, "%s: ", cmd_name);
  vfprintf(stderr, fmt, ap);
  fputc('\n', stderr);
  va_end(ap);
  return EXIT_USAGE;
}

/* Reports getopt's complaint about argv[optind - 1]. */
int bad_option(int c, char **argv) {
  const char *opt = argv[optind - 1];
  if (c == ':') return fail("option '%s' needs a value", opt);
  return fail("unknown option '%s' (see --help)", opt);
}

/* Loads a module of bricktool's (an importer kept out of bricktool so that
 * runs that do not need it do not pay for loading its libraries): from its
 * place beside bricktool's build directory, else wherever the dynamic
 * linker finds it, and looks up its n symbols into sym. 0, or an error in d
 * naming path (the input that needed it) and what. (The explicit path also
 * works where a sanitizer's runtime, not bricktool, is the one calling
 * dlopen.) */
static int load_module(const char *path, const char *dir, const char *file, const char *what,
                       const char *const *names, int n, void **sym, bv_diag *d) {
  char exe[4096], mod[4096 + 64];
  void *h = NULL;
  ssize_t len = readlink("/proc/self/exe", exe, sizeof exe - 1);
  if (len > 0) {
    exe[len] = '\0';
    char *slash = strrchr(exe, '/');
    if (slash != NULL) {
      *slash = '\0';
      snprintf(mod, sizeof mod, "%s/%s/%s", exe, dir, file);
      h = dlopen(mod, RTLD_NOW | RTLD_LOCAL);
    }
  }
  if (h == NULL) h = dlopen(file, RTLD_NOW | RTLD_LOCAL);
  if (h == NULL) return bv_diag_set(d, BV_EIO, "%s: cannot load the %s: %s", path, what, dlerror());
  for (int i = 0; i < n; i++)
    if ((sym[i] = dlsym(h, names[i])) == NULL) {
      bv_diag_set(d, BV_EIO, "%s: the %s lack %s", path, what, names[i]);
      dlclose(h);
      return d->code;
    }
  return 0;
}

#ifdef BV_HAVE_OPENVDB
/* The OpenVDB importer is a shared library loaded on the first .vdb input,
 * so that runs on raw input do not pay for binding OpenVDB's symbols. */
bt_vdb vdb;

int vdb_load(const char *path, bv_diag *d) {
  if (vdb.open != NULL) return 0;
  static const char *const names[] = {"bv_vdb_open", "bv_vdb_close",  "bv_vdb_grid_count",
                                      "bv_vdb_grid", "bv_vdb_select", "bv_vdb_read_slices"};
  void *sym[6];
  int rc =
      load_module(path, BV_VDB_MODULE_DIR, BV_VDB_MODULE, "OpenVDB importer", names, 6, sym, d);
  if (rc) return rc;
  /* POSIX guarantees that dlsym's object pointers convert to functions. */
  memcpy(&vdb.close, &sym[1], sizeof sym[1]);
  memcpy(&vdb.grid_count, &sym[2], sizeof sym[2]);
  memcpy(&vdb.grid, &sym[3], sizeof sym[3]);
  memcpy(&vdb.select, &sym[4], sizeof sym[4]);
  memcpy(&vdb.read_slices, &sym[5], sizeof sym[5]);
  memcpy(&vdb.open, &sym[0], sizeof sym[0]);
  return 0;
}
#endif

/* The importers of users' formats, a module loaded on first use. */
bt_imp imp;

int import_load(const char *path, bv_diag *d) {
  if (imp.open != NULL) return 0;
  static const char *const names[] = {"bv_source_open", "bv_source_close", "bv_source_get_info",
                                      "bv_source_read_slices", "bv_source_describe"};
  void *sym[5];
  int rc = load_module(path, BV_IMPORT_MODULE_DIR, BV_IMPORT_MODULE, "format importers", names, 5,
                       sym, d);
  if (rc) return rc;
  memcpy(&imp.close, &sym[1], sizeof sym[1]);
  memcpy(&imp.info, &sym[2], sizeof sym[2]);
  memcpy(&imp.read_slices, &sym[3], sizeof sym[3]);
  memcpy(&imp.describe, &sym[4], sizeof sym[4]);
  memcpy(&imp.open, &sym[0], sizeof sym[0]);
  return 0;
}

int is_vdb(const char *path) {
  size_t n = strlen(path);
  return n > 4 && strcasecmp(path + n - 4, ".vdb") == 0;
}
