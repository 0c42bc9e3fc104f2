/* bt.h - what bricktool's commands share: messages, option errors, and the
 * importers loaded on first use. Internal to bricktool. */
#ifndef BT_H
#define BT_H

#include <stddef.h>
#include <stdint.h>

#include "bv_error.h"
#include "bv_source.h"
#include "bv_writer.h"
#ifdef BV_HAVE_OPENVDB
#include "bv_vdb.h"
#endif

#define EXIT_DAMAGED 1
#define EXIT_USAGE   2

extern const char *cmd_name; /* "bricktool COMMAND", the prefix of messages */

/* Prints "CMD: message" to stderr; returns EXIT_USAGE. */
int fail(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
/* Reports getopt's complaint about argv[optind - 1]. */
int bad_option(int c, char **argv);
int is_vdb(const char *path);

/* The importers of users' formats (formats/), a module loaded on first use. */
typedef struct bt_imp {
  int (*open)(const char *path, const bv_source_opts *o, bv_source **out, bv_diag *d);
  void (*close)(bv_source *s);
  const bv_source_info *(*info)(const bv_source *s);
  int (*read_slices)(void *s, uint64_t z0, uint64_t nz, void *dst, bv_diag *d);
  void (*describe)(const bv_source *s, char *out, size_t cap);
} bt_imp;
extern bt_imp imp;
int import_load(const char *path, bv_diag *d);

#ifdef BV_HAVE_OPENVDB
/* The OpenVDB importer, a shared library loaded on the first .vdb input, so
 * that runs on raw input do not pay for binding OpenVDB's symbols. */
typedef struct bt_vdb {
  int (*open)(const char *path, bv_vdb **out, bv_diag *d);
  void (*close)(bv_vdb *v);
  int (*grid_count)(const bv_vdb *v);
  const bv_vdb_grid_info *(*grid)(const bv_vdb *v, int i);
  int (*select)(bv_vdb *v, const char *name, bv_vdb_meta *meta, bv_diag *d);
  bv_slice_fn read_slices;
} bt_vdb;
extern bt_vdb vdb;
int vdb_load(const char *path, bv_diag *d);
#endif

int cmd_info(int argc, char **argv);

#endif /* BT_H */
