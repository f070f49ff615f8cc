#include "mini_json.h"

#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *skip(const char *p) {
  while (*p && isspace((unsigned char)*p)) p++;
  return p;
}

static const char *parse_string(const char *p, char *out, int cap) {
  if (*p != '"') return NULL;
  p++;
  int n = 0;
  while (*p && *p != '"') {
    char c = *p++;
    if (c == '\\') {
      c = *p++;
      if (c == 'n') c = '\n';
      else if (c == 't') c = '\t';
      else if (c != '"' && c != '\\' && c != '/') return NULL;
    }
    if (n < cap - 1) out[n++] = c;
    else return NULL;
  }
  if (*p != '"') return NULL;
  out[n] = '\0';
  return p + 1;
}

static const char *parse_number(const char *p, double *out) {
  char *end = NULL;
  double v = strtod(p, &end);
  if (end == p) return NULL;
  *out = v;
  return end;
}

int mj_parse(const char *line, mj_object *out, char *err, int cap) {
  memset(out, 0, sizeof *out);
  const char *p = skip(line);
  if (*p != '{') { snprintf(err, cap, "expected a JSON object"); return -1; }
  p = skip(p + 1);
  if (*p == '}') return 0;
  for (;;) {
    if (out->count == MJ_MAX_KEYS) { snprintf(err, cap, "too many keys"); return -1; }
    mj_value *v = &out->values[out->count];
    p = parse_string(skip(p), v->key, MJ_MAX_TEXT);
    if (!p) { snprintf(err, cap, "expected a key string"); return -1; }
    p = skip(p);
    if (*p != ':') { snprintf(err, cap, "expected ':' after \"%s\"", v->key); return -1; }
    p = skip(p + 1);
    if (*p == '"') {
      v->type = MJ_STRING;
      p = parse_string(p, v->text, MJ_MAX_TEXT);
    } else if (*p == '[') {
      v->type = MJ_ARRAY;
      p = skip(p + 1);
      if (*p != ']') {
        for (;;) {
          if (v->array_len == MJ_MAX_ARRAY) { p = NULL; break; }
          p = parse_number(skip(p), &v->array[v->array_len++]);
          if (!p) break;
          p = skip(p);
          if (*p == ',') { p++; continue; }
          if (*p == ']') break;
          p = NULL;
          break;
        }
      }
      if (p) p++;
    } else if (strncmp(p, "true", 4) == 0) {
      v->type = MJ_BOOL; v->boolean = true; p += 4;
    } else if (strncmp(p, "false", 5) == 0) {
      v->type = MJ_BOOL; v->boolean = false; p += 5;
    } else if (strncmp(p, "null", 4) == 0) {
      v->type = MJ_NULL; p += 4;
    } else {
      v->type = MJ_NUMBER;
      p = parse_number(p, &v->number);
    }
    if (!p) { snprintf(err, cap, "bad value for \"%s\"", v->key); return -1; }
    out->count++;
    p = skip(p);
    if (*p == ',') { p++; continue; }
    if (*p == '}') break;
    snprintf(err, cap, "expected ',' or '}'");
    return -1;
  }
  p = skip(p + 1);
  if (*p) { snprintf(err, cap, "trailing text after the object"); return -1; }
  return 0;
}

const mj_value *mj_get(const mj_object *obj, const char *key) {
  for (int i = 0; i < obj->count; i++) {
    if (strcmp(obj->values[i].key, key) == 0) return &obj->values[i];
  }
  return NULL;
}
