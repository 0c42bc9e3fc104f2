/* bv_file.h - validated, read-only access to a brick file.
 *
 * bv_file_open checks the header, the brick table and the pyramid (structure
 * and checksums) before returning, so every entry a bv_file hands out points
 * inside the file and has sizes that fit. Payloads are checked against their
 * checksum when read with verify set.
 *
 * A bv_file is immutable after open; reads use pread, so several threads may
 * read bricks of one bv_file at once.
 */
#ifndef BV_FILE_H
#define BV_FILE_H

#include <stddef.h>
#include <stdint.h>

#include "bv_error.h"
#include "bv_format.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct bv_file bv_file;

/* Opens and validates path. On success *out owns an open descriptor. */
int bv_file_open(const char *path, bv_file **out, bv_diag *d);
/* Closes f; NULL does nothing. */
void bv_file_close(bv_file *f);

const bv_header *bv_file_header(const bv_file *f);
/* Levels of detail (1 for a version 1 file), and level l as a bv_file of
 * its own (level 0: f itself; NULL past the last): its header holds the
 * level's dims, grid, tables, spacing (2^l times level 0's), origin (the
 * centre of its first voxel's children) and value range, and every call
 * below works on it; it lives as long as f and names itself
 * "PATH (level l)" in messages. */
uint32_t bv_file_levels(const bv_file *f);
/* Where f's last payload ends (its data offset when it has none). */
uint64_t bv_file_payload_end(const bv_file *f);
const bv_file *bv_file_level(const bv_file *f, uint32_t l);
/* Time steps (1 unless a version 3 file), and step t as a bv_file of its own
 * (step 0: f itself; NULL past the last), with its own levels, tables and
 * value range, the same grid, type and frame, named "PATH (step t)" in
 * messages; it lives as long as f. Call on level 0 of step 0. */
uint32_t bv_file_steps(const bv_file *f);
const bv_file *bv_file_step(const bv_file *f, uint32_t t);
/* A time w (0 < w < 1) of the way from step a to step b (each a step's
 * level 0, of one file): a bv_file in memory, without payloads, with a's
 * grid and frame and f32 voxels, whose bricks bv_store_open_blend makes as
 * a + w (b - a), voxel by voxel. Its tables combine theirs: a brick
 * constant in both is constant (EMPTY where both are), any other holds the
 * union of their ranges, as do the pyramid and the value range; its levels
 * combine theirs the same way. Close with bv_file_close. */
int bv_file_blend(const bv_file *a, const bv_file *b, double w, bv_file **out, bv_diag *d);
/* Bricks of f (a step's level) whose payload is a reference to one stored
 * earlier in the file (0 in step 0 and in versions 1 and 2). */
uint64_t bv_file_references(const bv_file *f);
/* Step t's header with the value range and histogram over every step (each
 * step's bins counted at their centres in the whole range): what a series
 * is rendered against, the same in every step. */
void bv_file_series_header(const bv_file *f, uint32_t t, bv_header *out);
const char *bv_file_path(const bv_file *f);
int bv_file_fd(const bv_file *f);
/* Entry of brick id (0 <= id < nbricks; id = x + gx*(y + gy*z)). */
const bv_brick_entry *bv_file_entry(const bv_file *f, uint64_t id);
/* Brick ids in file (Morton) order: nbricks entries. */
const uint64_t *bv_file_morton_order(const bv_file *f);
/* Level l of the min/max pyramid; dims receives its size (may be NULL). */
const bv_range *bv_file_pyramid(const bv_file *f, uint32_t level, uint32_t dims[3]);
/* Bytes of one decoded brick: (B+4)^3 * voxel size. */
size_t bv_file_brick_bytes(const bv_file *f);
/* Brick coordinates of id. */
void bv_file_brick_coords(const bv_file *f, uint64_t id, uint32_t c[3]);

/* Reads brick id into dst (bv_file_brick_bytes bytes): decompresses, fills
 * EMPTY/HOMOGENEOUS bricks from the table, and, if verify, checks the
 * checksum. scratch may be NULL or hold at least the entry's stored size. */
int bv_file_read_brick(const bv_file *f, uint64_t id, void *dst, void *scratch, int verify,
                       bv_diag *d);

/* Decodes a stored payload of brick id (stored_size bytes at src, from a
 * mapping or a remote fetch) into dst, checking the checksum if verify. */
int bv_file_decode_payload(const bv_file *f, uint64_t id, const void *src, void *dst, int verify,
                           bv_diag *d);

/* Fills dst with the constant value of an EMPTY or HOMOGENEOUS brick. */
void bv_file_fill_constant(const bv_file *f, uint64_t id, void *dst);

/* Reads and checks every brick (of every level and step, when f is the
 * file itself); on the first bad one returns its error with d naming the
 * brick, its level and its step. */
int bv_file_verify(const bv_file *f, bv_diag *d);

/* Writes the volume as a little-endian raw file (x fastest) to out,
 * atomically, checking every brick's checksum. Memory: one brick layer. */
int bv_file_extract(const bv_file *f, const char *out, bv_diag *d);

#ifdef __cplusplus
}
#endif

#endif /* BV_FILE_H */
