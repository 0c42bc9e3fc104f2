/* bv_view_page.h - the viewer's page (view/page/), compiled in by
 * view/embed.cmake: one asset per file. */
#ifndef BV_VIEW_PAGE_H
#define BV_VIEW_PAGE_H

#include <stddef.h>

typedef struct bv_view_asset {
  const char *path; /* "/", "/viewer.js", ... */
  const char *type; /* its Content-Type */
  const unsigned char *data;
  size_t size;
} bv_view_asset;

/* The asset at uri (its query string ignored), or NULL. */
const bv_view_asset *bv_view_asset_find(const char *uri);

#endif
