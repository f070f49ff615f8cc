/* Compiled core of the grid planners: 8-connected A* (no corner cutting, octile heuristic), exact segment
 * collision checks on a cell grid (supercover traversal), and strict steepest descent on a potential map.
 *
 * Pure functions over plain buffers (buffer protocol, no numpy headers): the Python side in astar.py,
 * potential.py and shared/grid.py owns the arrays, validates arguments and converts units.
 * Grid convention: a C-contiguous (rows, cols) array of 1-byte cells, nonzero = blocked; cell index
 * i = row * cols + col; cell (row, col) spans [col, col + 1) x [row, row + 1) in cell units.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define SQRT2 1.4142135623730951

typedef struct {
    double f;  /* g + h */
    float h;   /* tie-break: among equal f, the node nearer the goal first */
    int32_t idx;
} HeapItem;

/* A binary min-heap with lazy deletion: a cell is pushed again when its g improves, stale entries are
 * skipped when popped (no position bookkeeping, fewer random writes than decrease-key). */
typedef struct {
    HeapItem *items;
    Py_ssize_t size, cap;
} Heap;

static inline int item_less(const HeapItem *a, const HeapItem *b) {
    return a->f < b->f || (a->f == b->f && a->h < b->h);
}

static int heap_push(Heap *hp, double f, float h, int32_t idx) {
    if (hp->size == hp->cap) {
        Py_ssize_t cap = hp->cap ? 2 * hp->cap : 1024;
        HeapItem *items = (HeapItem *)PyMem_RawRealloc(hp->items, sizeof(HeapItem) * (size_t)cap);
        if (!items) return -1;
        hp->items = items;
        hp->cap = cap;
    }
    Py_ssize_t k = hp->size++;
    HeapItem it = {f, h, idx};
    while (k > 0) {
        Py_ssize_t parent = (k - 1) >> 1;
        if (!item_less(&it, &hp->items[parent])) break;
        hp->items[k] = hp->items[parent];
        k = parent;
    }
    hp->items[k] = it;
    return 0;
}

static inline HeapItem heap_pop(Heap *hp) {
    HeapItem top = hp->items[0];
    HeapItem last = hp->items[--hp->size];
    Py_ssize_t n = hp->size, k = 0;
    for (;;) {
        Py_ssize_t c = 2 * k + 1;
        if (c >= n) break;
        Py_ssize_t best = c, stop = c + 2 < n ? c + 2 : n;
        for (Py_ssize_t j = c + 1; j < stop; j++)
            if (item_less(&hp->items[j], &hp->items[best])) best = j;
        if (!item_less(&hp->items[best], &last)) break;
        hp->items[k] = hp->items[best];
        k = best;
    }
    if (n > 0) hp->items[k] = last;
    return top;
}

static inline double octile(Py_ssize_t r, Py_ssize_t c, Py_ssize_t gr, Py_ssize_t gc) {
    Py_ssize_t dr = r > gr ? r - gr : gr - r;
    Py_ssize_t dc = c > gc ? c - gc : gc - c;
    Py_ssize_t lo = dr < dc ? dr : dc, hi = dr < dc ? dc : dr;
    return (double)(hi - lo) + SQRT2 * (double)lo;
}

static int get_grid(PyObject *obj, Py_buffer *view, Py_ssize_t *rows, Py_ssize_t *cols, int writable) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) return -1;
    if (view->ndim != 2 || view->itemsize != 1) {
        PyErr_SetString(PyExc_ValueError, "grid must be a C-contiguous 2-D array of 1-byte cells (bool/uint8)");
        PyBuffer_Release(view);
        return -1;
    }
    *rows = view->shape[0];
    *cols = view->shape[1];
    if (*rows <= 0 || *cols <= 0 || *rows * *cols > INT32_MAX) {
        PyErr_SetString(PyExc_ValueError, "grid must have 1 .. 2**31-1 cells");
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static const int DR[8] = {0, 0, 1, -1, 1, 1, -1, -1};
static const int DC[8] = {1, -1, 0, 0, 1, -1, 1, -1};

/* astar(blocked, start, goal, max_expansions=-1, targets=None)
 *   -> (status, path bytes of int32 cell indices start..end, cost in cells, expansions)
 * status 0: reached the goal (or a target cell), 1: no path, 2: expansion limit hit.
 * Costs 1 and sqrt(2); a diagonal move needs both orthogonal neighbours free. With `targets` (a buffer
 * shaped like the grid), the search also stops at the first expanded cell whose target byte is nonzero.
 * Works on a padded copy of the grid (a blocked frame, so no bounds checks) whose bytes carry flags:
 * 1 blocked, 2 closed, 4 target, 8 seen (g is only read for seen cells: no initialisation pass). */
enum { F_BLOCKED = 1, F_CLOSED = 2, F_TARGET = 4, F_SEEN = 8 }; /* F_SEEN: g holds a value */

static PyObject *py_astar(PyObject *self, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"blocked", "start", "goal", "max_expansions", "targets", NULL};
    PyObject *grid_obj, *targets_obj = Py_None;
    Py_ssize_t start, goal, max_exp = -1;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "Onn|nO", kwlist, &grid_obj, &start, &goal, &max_exp,
                                     &targets_obj))
        return NULL;
    Py_buffer gv, tv;
    Py_ssize_t rows, cols;
    if (get_grid(grid_obj, &gv, &rows, &cols, 0) < 0) return NULL;
    const uint8_t *blocked = (const uint8_t *)gv.buf;
    const uint8_t *targets = NULL;
    int have_targets = 0;
    uint8_t *flags = NULL;
    double *g = NULL;
    int32_t *parent = NULL;
    Heap hp = {NULL, 0, 0};
    if (targets_obj != Py_None) {
        Py_ssize_t tr, tc;
        if (get_grid(targets_obj, &tv, &tr, &tc, 0) < 0) {
            PyBuffer_Release(&gv);
            return NULL;
        }
        have_targets = 1;
        if (tr != rows || tc != cols) {
            PyErr_SetString(PyExc_ValueError, "targets must have the grid's shape");
            goto fail;
        }
        targets = (const uint8_t *)tv.buf;
    }
    Py_ssize_t n = rows * cols;
    if (start < 0 || start >= n || goal < 0 || goal >= n) {
        PyErr_SetString(PyExc_IndexError, "start or goal cell index outside the grid");
        goto fail;
    }
    Py_ssize_t pc = cols + 2, pn = (rows + 2) * pc;
    if (pn > INT32_MAX) {
        PyErr_SetString(PyExc_ValueError, "grid too large");
        goto fail;
    }
    flags = (uint8_t *)PyMem_RawMalloc((size_t)pn);
    g = (double *)PyMem_RawMalloc(sizeof(double) * (size_t)pn);
    parent = (int32_t *)PyMem_RawMalloc(sizeof(int32_t) * (size_t)pn);
    if (!flags || !g || !parent) {
        PyErr_NoMemory();
        goto fail;
    }
    Py_ssize_t expansions = 0;
    int status = 1, oom = 0;
    Py_ssize_t end = -1;
    Py_BEGIN_ALLOW_THREADS
    memset(flags, F_BLOCKED, (size_t)pc);
    memset(flags + (rows + 1) * pc, F_BLOCKED, (size_t)pc);
    for (Py_ssize_t r = 0; r < rows; r++) {
        uint8_t *row = flags + (r + 1) * pc;
        row[0] = row[cols + 1] = F_BLOCKED;
        const uint8_t *src = blocked + r * cols;
        const uint8_t *tsrc = targets ? targets + r * cols : NULL;
        for (Py_ssize_t c = 0; c < cols; c++)
            row[c + 1] = (uint8_t)((src[c] ? F_BLOCKED : 0) | (tsrc && tsrc[c] ? F_TARGET : 0));
    }
    const Py_ssize_t off[8] = {1, -1, pc, -pc, pc + 1, pc - 1, -pc + 1, -pc - 1};
    Py_ssize_t gr = goal / cols + 1, gcn = goal % cols + 1;
    Py_ssize_t ps = (start / cols + 1) * pc + start % cols + 1;
    Py_ssize_t pg = gr * pc + gcn;
    g[ps] = 0.0;
    flags[ps] |= F_SEEN;
    parent[ps] = -1;
    double h0 = octile(ps / pc, ps % pc, gr, gcn);
    if (heap_push(&hp, h0, (float)h0, (int32_t)ps) < 0) oom = 1;
    while (!oom && hp.size > 0) {
        HeapItem cur = heap_pop(&hp);
        Py_ssize_t u = cur.idx;
        if (flags[u] & F_CLOSED) continue; /* stale entry */
        if (u == pg || (flags[u] & F_TARGET)) {
            status = 0;
            end = u;
            break;
        }
        if (max_exp >= 0 && expansions >= max_exp) {
            status = 2;
            break;
        }
        flags[u] |= F_CLOSED;
        expansions++;
        Py_ssize_t r = u / pc, c = u - r * pc;
        double gu = g[u];
        for (int k = 0; k < 8; k++) {
            Py_ssize_t v = u + off[k];
            if (flags[v] & (F_BLOCKED | F_CLOSED)) continue;
            double step = 1.0;
            if (k >= 4) {
                /* no corner cutting: both orthogonal neighbours free (closed ones are free too) */
                if ((flags[u + (k == 4 || k == 6 ? 1 : -1)] | flags[u + (k < 6 ? pc : -pc)]) & F_BLOCKED) continue;
                step = SQRT2;
            }
            double gn = gu + step;
            if ((flags[v] & F_SEEN) && gn >= g[v]) continue;
            g[v] = gn;
            flags[v] |= F_SEEN;
            parent[v] = (int32_t)u;
            double hv = octile(r + DR[k], c + DC[k], gr, gcn);
            if (heap_push(&hp, gn + hv, (float)hv, (int32_t)v) < 0) {
                oom = 1;
                break;
            }
        }
    }
    Py_END_ALLOW_THREADS
    if (oom) {
        PyErr_NoMemory();
        goto fail;
    }
    PyObject *path_bytes;
    double cost = 0.0;
    if (status == 0) {
        Py_ssize_t len = 0;
        for (Py_ssize_t v = end; v != -1; v = parent[v]) len++;
        path_bytes = PyBytes_FromStringAndSize(NULL, len * (Py_ssize_t)sizeof(int32_t));
        if (!path_bytes) goto fail;
        int32_t *out = (int32_t *)PyBytes_AS_STRING(path_bytes);
        Py_ssize_t k = len - 1;
        for (Py_ssize_t v = end; v != -1; v = parent[v]) out[k--] = (int32_t)((v / pc - 1) * cols + (v % pc - 1));
        cost = g[end];
    } else {
        path_bytes = PyBytes_FromStringAndSize(NULL, 0);
        if (!path_bytes) goto fail;
    }
    PyMem_RawFree(flags);
    PyMem_RawFree(g);
    PyMem_RawFree(parent);
    PyMem_RawFree(hp.items);
    PyBuffer_Release(&gv);
    if (have_targets) PyBuffer_Release(&tv);
    return Py_BuildValue("iNdn", status, path_bytes, cost, expansions);

fail:
    PyMem_RawFree(flags);
    PyMem_RawFree(g);
    PyMem_RawFree(parent);
    PyMem_RawFree(hp.items);
    PyBuffer_Release(&gv);
    if (have_targets) PyBuffer_Release(&tv);
    return NULL;
}

/* Jump point search (Harabor and Grastien 2011) in the variant without corner cutting: the same optimal
 * paths as A* on the 8-connected grid (costs 1 and sqrt 2, a diagonal needs both orthogonal cells free),
 * with far fewer heap operations, since straight and diagonal runs are scanned instead of expanded.
 * Forced neighbours without corner cutting: moving straight (dc) into cell n, the side cell n+-pc is forced
 * when it is free and the cell behind it (n+-pc-dc) is blocked (the parent could not reach it diagonally).
 * A diagonal move has no forced neighbours; it stops where a straight jump from it finds a jump point. */
#define FREE(i) (!(flags[(i)] & F_BLOCKED))

static Py_ssize_t jump(const uint8_t *flags, Py_ssize_t pc, Py_ssize_t i, int dr, int dc, Py_ssize_t goal) {
    const Py_ssize_t dv = (Py_ssize_t)dr * pc;
    for (;;) {
        if (flags[i] & F_BLOCKED) return -1;
        if (i == goal) return i;
        if (dr && dc) {
            if (jump(flags, pc, i + dc, 0, dc, goal) >= 0 || jump(flags, pc, i + dv, dr, 0, goal) >= 0) return i;
            if (!FREE(i + dc) || !FREE(i + dv)) return -1; /* no corner cutting */
            i += dv + dc;
        } else if (dc) {
            if ((FREE(i + pc) && !FREE(i + pc - dc)) || (FREE(i - pc) && !FREE(i - pc - dc))) return i;
            i += dc;
        } else {
            if ((FREE(i + 1) && !FREE(i + 1 - dv)) || (FREE(i - 1) && !FREE(i - 1 - dv))) return i;
            i += dv;
        }
    }
}

static inline int sgn(Py_ssize_t v) { return (v > 0) - (v < 0); }

/* jps(blocked, start, goal, max_expansions=-1) -> like astar(); expansions count jump points. */
static PyObject *py_jps(PyObject *self, PyObject *args, PyObject *kw) {
    static char *kwlist[] = {"blocked", "start", "goal", "max_expansions", NULL};
    PyObject *grid_obj;
    Py_ssize_t start, goal, max_exp = -1;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "Onn|n", kwlist, &grid_obj, &start, &goal, &max_exp)) return NULL;
    Py_buffer gv;
    Py_ssize_t rows, cols;
    if (get_grid(grid_obj, &gv, &rows, &cols, 0) < 0) return NULL;
    const uint8_t *blocked = (const uint8_t *)gv.buf;
    uint8_t *flags = NULL;
    double *g = NULL;
    int32_t *parent = NULL;
    Heap hp = {NULL, 0, 0};
    Py_ssize_t n = rows * cols;
    if (start < 0 || start >= n || goal < 0 || goal >= n) {
        PyErr_SetString(PyExc_IndexError, "start or goal cell index outside the grid");
        goto fail;
    }
    Py_ssize_t pc = cols + 2, pn = (rows + 2) * pc;
    if (pn > INT32_MAX) {
        PyErr_SetString(PyExc_ValueError, "grid too large");
        goto fail;
    }
    flags = (uint8_t *)PyMem_RawMalloc((size_t)pn);
    g = (double *)PyMem_RawMalloc(sizeof(double) * (size_t)pn);
    parent = (int32_t *)PyMem_RawMalloc(sizeof(int32_t) * (size_t)pn);
    if (!flags || !g || !parent) {
        PyErr_NoMemory();
        goto fail;
    }
    Py_ssize_t expansions = 0, end = -1, path_len = 0;
    int status = 1, oom = 0;
    const Py_ssize_t ps = (start / cols + 1) * pc + start % cols + 1;
    Py_BEGIN_ALLOW_THREADS
    memset(flags, F_BLOCKED, (size_t)pc);
    memset(flags + (rows + 1) * pc, F_BLOCKED, (size_t)pc);
    for (Py_ssize_t r = 0; r < rows; r++) {
        uint8_t *row = flags + (r + 1) * pc;
        row[0] = row[cols + 1] = F_BLOCKED;
        const uint8_t *src = blocked + r * cols;
        for (Py_ssize_t c = 0; c < cols; c++) row[c + 1] = src[c] ? F_BLOCKED : 0;
    }
    Py_ssize_t gr = goal / cols + 1, gcn = goal % cols + 1;
    Py_ssize_t pg = gr * pc + gcn;
    g[ps] = 0.0;
    flags[ps] |= F_SEEN;
    parent[ps] = -1;
    double h0 = octile(ps / pc, ps % pc, gr, gcn);
    if (heap_push(&hp, h0, (float)h0, (int32_t)ps) < 0) oom = 1;
    while (!oom && hp.size > 0) {
        HeapItem cur = heap_pop(&hp);
        Py_ssize_t u = cur.idx;
        if (flags[u] & F_CLOSED) continue;
        if (u == pg) {
            status = 0;
            end = u;
            break;
        }
        if (max_exp >= 0 && expansions >= max_exp) {
            status = 2;
            break;
        }
        flags[u] |= F_CLOSED;
        expansions++;
        Py_ssize_t r = u / pc, c = u - r * pc;
        int dirs[8][2];
        int nd = 0;
        if (parent[u] < 0) {
            for (int k = 0; k < 8; k++) {
                dirs[nd][0] = DR[k];
                dirs[nd][1] = DC[k];
                nd++;
            }
        } else {
            Py_ssize_t p = parent[u], pr = p / pc;
            int dr = sgn(r - pr), dc = sgn(c - (p - pr * pc));
            if (dr && dc) {
                dirs[nd][0] = dr, dirs[nd][1] = 0, nd++;
                dirs[nd][0] = 0, dirs[nd][1] = dc, nd++;
                dirs[nd][0] = dr, dirs[nd][1] = dc, nd++;
            } else if (dc) {
                dirs[nd][0] = 0, dirs[nd][1] = dc, nd++;
                for (int s = -1; s <= 1; s += 2) {
                    dirs[nd][0] = s, dirs[nd][1] = 0, nd++;
                    dirs[nd][0] = s, dirs[nd][1] = dc, nd++;
                }
            } else {
                dirs[nd][0] = dr, dirs[nd][1] = 0, nd++;
                for (int s = -1; s <= 1; s += 2) {
                    dirs[nd][0] = 0, dirs[nd][1] = s, nd++;
                    dirs[nd][0] = dr, dirs[nd][1] = s, nd++;
                }
            }
        }
        for (int k = 0; k < nd; k++) {
            int dr = dirs[k][0], dc = dirs[k][1];
            Py_ssize_t v = u + (Py_ssize_t)dr * pc + dc;
            if (flags[v] & F_BLOCKED) continue;
            if (dr && dc && (!FREE(u + dc) || !FREE(u + (Py_ssize_t)dr * pc))) continue;
            Py_ssize_t j = jump(flags, pc, v, dr, dc, pg);
            if (j < 0 || (flags[j] & F_CLOSED)) continue;
            Py_ssize_t jr = j / pc, jc = j - jr * pc;
            Py_ssize_t steps = jr > r ? jr - r : r - jr;
            if (!steps) steps = jc > c ? jc - c : c - jc;
            double gn = g[u] + (dr && dc ? SQRT2 : 1.0) * (double)steps;
            if ((flags[j] & F_SEEN) && gn >= g[j]) continue;
            g[j] = gn;
            flags[j] |= F_SEEN;
            parent[j] = (int32_t)u;
            double hv = octile(jr, jc, gr, gcn);
            if (heap_push(&hp, gn + hv, (float)hv, (int32_t)j) < 0) {
                oom = 1;
                break;
            }
        }
    }
    if (status == 0) {
        for (Py_ssize_t v = end; parent[v] != -1; v = parent[v]) {
            Py_ssize_t p = parent[v], vr = v / pc, prr = p / pc;
            Py_ssize_t a = vr > prr ? vr - prr : prr - vr, b = (v - vr * pc) - (p - prr * pc);
            if (b < 0) b = -b;
            path_len += a > b ? a : b;
        }
        path_len += 1;
    }
    Py_END_ALLOW_THREADS
    if (oom) {
        PyErr_NoMemory();
        goto fail;
    }
    PyObject *path_bytes = PyBytes_FromStringAndSize(NULL, (status == 0 ? path_len : 0) * (Py_ssize_t)sizeof(int32_t));
    if (!path_bytes) goto fail;
    double cost = 0.0;
    if (status == 0) {
        int32_t *out = (int32_t *)PyBytes_AS_STRING(path_bytes);
        Py_ssize_t k = path_len - 1;
        for (Py_ssize_t v = end; parent[v] != -1; v = parent[v]) {
            Py_ssize_t p = parent[v];
            Py_ssize_t vr = v / pc, vc = v - vr * pc, pr = p / pc, pcc = p - pr * pc;
            int dr = sgn(pr - vr), dc = sgn(pcc - vc);
            for (Py_ssize_t rr = vr, cc = vc; rr != pr || cc != pcc; rr += dr, cc += dc)
                out[k--] = (int32_t)((rr - 1) * cols + (cc - 1));
        }
        out[k] = (int32_t)((ps / pc - 1) * cols + (ps % pc - 1));
        cost = g[end];
    }
    PyMem_RawFree(flags);
    PyMem_RawFree(g);
    PyMem_RawFree(parent);
    PyMem_RawFree(hp.items);
    PyBuffer_Release(&gv);
    return Py_BuildValue("iNdn", status, path_bytes, cost, expansions);

fail:
    PyMem_RawFree(flags);
    PyMem_RawFree(g);
    PyMem_RawFree(parent);
    PyMem_RawFree(hp.items);
    PyBuffer_Release(&gv);
    return NULL;
}
#undef FREE

static inline int cell_blocked(const uint8_t *b, Py_ssize_t rows, Py_ssize_t cols, Py_ssize_t r, Py_ssize_t c) {
    return r < 0 || r >= rows || c < 0 || c >= cols || b[r * cols + c];
}

/* One segment from (x0, y0) to (x1, y1) in cell units (x = column axis): 1 if every cell whose interior it
 * crosses is free. Where it passes exactly through a cell corner (within tol), both cells beside the corner
 * must be free too, the same rule as A*'s no corner cutting. Outside the grid counts as blocked. */
static int segment_free(const uint8_t *b, Py_ssize_t rows, Py_ssize_t cols, double x0, double y0, double x1,
                        double y1) {
    const double tol = 1e-9;
    Py_ssize_t c = (Py_ssize_t)floor(x0), r = (Py_ssize_t)floor(y0);
    Py_ssize_t ce = (Py_ssize_t)floor(x1), re = (Py_ssize_t)floor(y1);
    if (cell_blocked(b, rows, cols, r, c)) return 0;
    double dx = x1 - x0, dy = y1 - y0;
    int sx = dx > 0 ? 1 : (dx < 0 ? -1 : 0), sy = dy > 0 ? 1 : (dy < 0 ? -1 : 0);
    double tdx = sx ? fabs(1.0 / dx) : INFINITY, tdy = sy ? fabs(1.0 / dy) : INFINITY;
    double tmx = sx > 0 ? (floor(x0) + 1.0 - x0) * tdx : (sx < 0 ? (x0 - floor(x0)) * tdx : INFINITY);
    double tmy = sy > 0 ? (floor(y0) + 1.0 - y0) * tdy : (sy < 0 ? (y0 - floor(y0)) * tdy : INFINITY);
    /* a start exactly on a boundary moving in the negative direction crosses it at t = 0 */
    double len = hypot(dx, dy);
    double ttol = len > 0 ? tol / len : tol;
    Py_ssize_t guard = 4 * (labs((long)(ce - c)) + labs((long)(re - r))) + 8;
    while (guard-- > 0) {
        double tn = tmx < tmy ? tmx : tmy;
        if (tn >= 1.0 - ttol) break; /* the next crossing is at (or beyond) the end point */
        if (fabs(tmx - tmy) <= ttol) {
            /* through a corner: the two side cells and the diagonal one (a corner at the start point is
             * only touched there, and is not a crossing) */
            if (tn > ttol &&
                (cell_blocked(b, rows, cols, r, c + sx) || cell_blocked(b, rows, cols, r + sy, c)))
                return 0;
            c += sx;
            r += sy;
            tmx += tdx;
            tmy += tdy;
        } else if (tmx < tmy) {
            c += sx;
            tmx += tdx;
        } else {
            r += sy;
            tmy += tdy;
        }
        if (cell_blocked(b, rows, cols, r, c)) return 0;
    }
    /* the cell holding the end point, even when the segment only reaches its boundary */
    if (cell_blocked(b, rows, cols, re, ce)) return 0;
    return 1;
}

/* segments_free(blocked, segments) -> bytes, one 0/1 per segment; segments: float64 buffer (M, 4) of
 * x0, y0, x1, y1 in cell units. */
static PyObject *py_segments_free(PyObject *self, PyObject *args) {
    PyObject *grid_obj, *seg_obj;
    if (!PyArg_ParseTuple(args, "OO", &grid_obj, &seg_obj)) return NULL;
    Py_buffer gv, sv;
    Py_ssize_t rows, cols;
    if (get_grid(grid_obj, &gv, &rows, &cols, 0) < 0) return NULL;
    if (PyObject_GetBuffer(seg_obj, &sv, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&gv);
        return NULL;
    }
    if (sv.itemsize != 8 || sv.format == NULL || strcmp(sv.format, "d") != 0 || (sv.len / 8) % 4 != 0) {
        PyErr_SetString(PyExc_ValueError, "segments must be a C-contiguous float64 array of shape (M, 4)");
        PyBuffer_Release(&gv);
        PyBuffer_Release(&sv);
        return NULL;
    }
    Py_ssize_t m = sv.len / 32;
    PyObject *out = PyBytes_FromStringAndSize(NULL, m);
    if (!out) {
        PyBuffer_Release(&gv);
        PyBuffer_Release(&sv);
        return NULL;
    }
    uint8_t *o = (uint8_t *)PyBytes_AS_STRING(out);
    const double *s = (const double *)sv.buf;
    const uint8_t *b = (const uint8_t *)gv.buf;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < m; i++) {
        const double *q = s + 4 * i;
        if (!(isfinite(q[0]) && isfinite(q[1]) && isfinite(q[2]) && isfinite(q[3])))
            o[i] = 0;
        else
            o[i] = (uint8_t)segment_free(b, rows, cols, q[0], q[1], q[2], q[3]);
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&gv);
    PyBuffer_Release(&sv);
    return out;
}

/* descend(potential, blocked, start, goal, max_steps) -> (status, path bytes of int32 cell indices)
 * Strict steepest descent over the 8 neighbours (no corner cutting): each step goes to the free neighbour of
 * lowest potential if it is strictly lower than the current cell. Status 0: reached the goal, 1: stuck at a
 * local minimum (the last cell of the path), 2: step limit. Strict descent cannot revisit a cell, so it
 * cannot oscillate. potential: float64 buffer shaped like the grid. */
static PyObject *py_descend(PyObject *self, PyObject *args) {
    PyObject *pot_obj, *grid_obj;
    Py_ssize_t start, goal, max_steps;
    if (!PyArg_ParseTuple(args, "OOnnn", &pot_obj, &grid_obj, &start, &goal, &max_steps)) return NULL;
    Py_buffer gv, pv;
    Py_ssize_t rows, cols;
    if (get_grid(grid_obj, &gv, &rows, &cols, 0) < 0) return NULL;
    if (PyObject_GetBuffer(pot_obj, &pv, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&gv);
        return NULL;
    }
    Py_ssize_t n = rows * cols;
    if (pv.itemsize != 8 || pv.format == NULL || strcmp(pv.format, "d") != 0 || pv.len != 8 * n) {
        PyErr_SetString(PyExc_ValueError, "potential must be a C-contiguous float64 array of the grid's shape");
        goto fail;
    }
    if (start < 0 || start >= n || goal < 0 || goal >= n || max_steps < 0) {
        PyErr_SetString(PyExc_IndexError, "start or goal cell outside the grid, or negative max_steps");
        goto fail;
    }
    const double *pot = (const double *)pv.buf;
    const uint8_t *b = (const uint8_t *)gv.buf;
    int32_t *path = (int32_t *)PyMem_RawMalloc(sizeof(int32_t) * (size_t)(max_steps + 1));
    if (!path) {
        PyErr_NoMemory();
        goto fail;
    }
    Py_ssize_t len = 0;
    int status = 2;
    Py_ssize_t u = start;
    path[len++] = (int32_t)u;
    while (len <= max_steps) {
        if (u == goal) {
            status = 0;
            break;
        }
        Py_ssize_t r = u / cols, c = u % cols, best = -1;
        double best_p = pot[u];
        for (int k = 0; k < 8; k++) {
            Py_ssize_t nr = r + DR[k], nc = c + DC[k];
            if (cell_blocked(b, rows, cols, nr, nc)) continue;
            if (k >= 4 && (b[r * cols + nc] || b[nr * cols + c])) continue;
            Py_ssize_t v = nr * cols + nc;
            if (pot[v] < best_p) {
                best_p = pot[v];
                best = v;
            }
        }
        if (best < 0) {
            status = 1;
            break;
        }
        u = best;
        path[len++] = (int32_t)u;
    }
    if (status == 2 && u == goal) status = 0;
    PyObject *out = PyBytes_FromStringAndSize((const char *)path, len * (Py_ssize_t)sizeof(int32_t));
    PyMem_RawFree(path);
    PyBuffer_Release(&gv);
    PyBuffer_Release(&pv);
    if (!out) return NULL;
    return Py_BuildValue("iN", status, out);
fail:
    PyBuffer_Release(&gv);
    PyBuffer_Release(&pv);
    return NULL;
}

static PyMethodDef methods[] = {
    {"astar", (PyCFunction)(void (*)(void))py_astar, METH_VARARGS | METH_KEYWORDS,
     "astar(blocked, start, goal, max_expansions=-1, targets=None) -> (status, path, cost_cells, expansions)"},
    {"jps", (PyCFunction)(void (*)(void))py_jps, METH_VARARGS | METH_KEYWORDS,
     "jps(blocked, start, goal, max_expansions=-1) -> (status, path, cost_cells, expansions)"},
    {"segments_free", py_segments_free, METH_VARARGS,
     "segments_free(blocked, segments) -> bytes of 0/1, segments (M, 4) float64 in cell units"},
    {"descend", py_descend, METH_VARARGS,
     "descend(potential, blocked, start, goal, max_steps) -> (status, path)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_astar",
                                    "Compiled core of the grid planners (A*, segment checks, descent).", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__astar(void) { return PyModule_Create(&module); }
