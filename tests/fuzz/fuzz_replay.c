/* fuzz_replay.c - replays fuzz inputs without libFuzzer (for ctest).
 *
 * usage: fuzz_replay PATH...          run every file (directories: their
 *                                     files); exit 0 unless one crashes
 *        fuzz_replay --expect LIST    LIST holds lines "FILE CODE TEXT...":
 *                                     FILE (beside LIST) must fail with the
 *                                     bv error CODE (e.g. BV_EFORMAT) and a
 *                                     message containing TEXT */
#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "bv_fuzz.h"

static unsigned char *slurp(const char *path, size_t *n) {
  FILE *f = fopen(path, "rb");
  if (f == NULL) return NULL;
  size_t cap = 1 << 16, len = 0;
  unsigned char *b = malloc(cap);
  for (size_t r; b && (r = fread(b + len, 1, cap - len, f)) > 0;) {
    len += r;
    if (len == cap) {
      unsigned char *nb = realloc(b, cap *= 2);
      if (nb == NULL) free(b);
      b = nb;
    }
  }
  fclose(f);
  *n = len;
  return b;
}

static int run_file(const char *path, int *count) {
  size_t n;
  unsigned char *b = slurp(path, &n);
  if (b == NULL) {
    fprintf(stderr, "fuzz_replay: %s: cannot read\n", path);
    return 1;
  }
  bv_diag d = {0};
  bv_fuzz_run(b, n, &d);
  free(b);
  ++*count;
  return 0;
}

static int run_path(const char *path, int *count) {
  struct stat st;
  if (stat(path, &st) != 0) {
    fprintf(stderr, "fuzz_replay: %s: not found\n", path);
    return 1;
  }
  if (!S_ISDIR(st.st_mode)) return run_file(path, count);
  DIR *dir = opendir(path);
  if (dir == NULL) return 1;
  int rc = 0;
  for (struct dirent *e; (e = readdir(dir)) != NULL;) {
    if (e->d_name[0] == '.') continue;
    char sub[4096];
    snprintf(sub, sizeof sub, "%s/%s", path, e->d_name);
    rc |= run_path(sub, count);
  }
  closedir(dir);
  return rc;
}

static int expect(const char *list) {
  FILE *f = fopen(list, "r");
  if (f == NULL) {
    fprintf(stderr, "fuzz_replay: %s: cannot read\n", list);
    return 1;
  }
  char dir[4096];
  snprintf(dir, sizeof dir, "%s", list);
  char *slash = strrchr(dir, '/');
  if (slash)
    *slash = '\0';
  else
    snprintf(dir, sizeof dir, ".");
  char line[1024];
  int total = 0, bad = 0;
  while (fgets(line, sizeof line, f)) {
    line[strcspn(line, "\n")] = '\0';
    if (line[0] == '#' || line[0] == '\0') continue;
    char name[256], code[64];
    int used = 0;
    if (sscanf(line, "%255s %63s %n", name, code, &used) < 2) {
      fprintf(stderr, "%s: bad line '%s'\n", list, line);
      bad++;
      continue;
    }
    const char *text = line + used;
    char path[4600];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    size_t n;
    unsigned char *b = slurp(path, &n);
    total++;
    if (b == NULL) {
      fprintf(stderr, "FAIL %s: cannot read\n", name);
      bad++;
      continue;
    }
    bv_diag d = {0};
    int rc = bv_fuzz_run(b, n, &d);
    free(b);
    if (strcmp(bv_err_name(rc), code) != 0 || strstr(d.msg, text) == NULL) {
      fprintf(stderr, "FAIL %s: got %s '%s', want %s '%s'\n", name, bv_err_name(rc), d.msg, code,
              text);
      bad++;
    } else {
      printf("ok   %-32s %-14s %s\n", name, code, d.msg);
    }
  }
  fclose(f);
  printf("%d of %d bad inputs failed as expected\n", total - bad, total);
  return bad != 0 || total == 0;
}

int main(int argc, char **argv) {
  if (argc == 3 && strcmp(argv[1], "--expect") == 0) return expect(argv[2]);
  if (argc < 2) {
    fprintf(stderr, "usage: fuzz_replay PATH... | fuzz_replay --expect LIST\n");
    return 2;
  }
  int rc = 0, count = 0;
  for (int i = 1; i < argc; i++) rc |= run_path(argv[i], &count);
  printf("%d inputs replayed\n", count);
  return rc || count == 0;
}
