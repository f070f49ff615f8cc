/* A tiny parser for the harness's control lines: one flat JSON object per line whose values are strings,
 * numbers, booleans, null or arrays of numbers. Enough for {"cmd": "set_ranges", "ranges_m": [0.5, 0, 1, 2]}. */
#ifndef MINI_JSON_H
#define MINI_JSON_H

#include <stdbool.h>

#define MJ_MAX_KEYS 16
#define MJ_MAX_ARRAY 16
#define MJ_MAX_TEXT 64

typedef enum { MJ_STRING, MJ_NUMBER, MJ_BOOL, MJ_NULL, MJ_ARRAY } mj_type;

typedef struct {
  char key[MJ_MAX_TEXT];
  mj_type type;
  char text[MJ_MAX_TEXT];
  double number;
  bool boolean;
  double array[MJ_MAX_ARRAY];
  int array_len;
} mj_value;

typedef struct {
  mj_value values[MJ_MAX_KEYS];
  int count;
} mj_object;

/* Returns 0 on success, -1 with a reason in err (cap bytes) otherwise. */
int mj_parse(const char *line, mj_object *out, char *err, int cap);
const mj_value *mj_get(const mj_object *obj, const char *key);

#endif
