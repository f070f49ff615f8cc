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
    double h;  /* tie-break: among equal f, the node nearer the goal first */
    int32_t idx;
} HeapItem;

typedef struct {
    HeapItem *items;
    int32_t *pos; /* position of each cell in the heap; -1 = never seen, -2 = closed */
    Py_ssize_t size;
} Heap;

static inline int item_less(const HeapItem *a, const HeapItem *b) {
    return a->f < b->f || (a->f == b->f && a->h < b->h);
}

static inline void heap_sift_up(Heap *hp, Py_ssize_t k) {
    HeapItem it = hp->items[k];
    while (k > 0) {
        Py_ssize_t parent = (k - 1) >> 1;
        if (!item_less(&it, &hp->items[parent])) break;
        hp->items[k] = hp->items[parent];
        hp->pos[hp->items[k].idx] = (int32_t)k;
        k = parent;
    }
    hp->items[k] = it;
    hp->pos[it.idx] = (int32_t)k;
}

static inline void heap_sift_down(Heap *hp, Py_ssize_t k) {
    HeapItem it = hp->items[k];
    Py_ssize_t n = hp->size;
    for (;;) {
        Py_ssize_t c = 2 * k + 1;
        if (c >= n) break;
        if (c + 1 < n && item_less(&hp->items[c + 1], &hp->items[c])) c++;
        if (!item_less(&hp->items[c], &it)) break;
        hp->items[k] = hp->items[c];
        hp->pos[hp->items[k].idx] = (int32_t)k;
        k = c;
    }
    hp->items[k] = it;
    hp->pos[it.idx] = (int32_t)k;
}

static inline HeapItem heap_pop(Heap *hp) {
    HeapItem top = hp->items[0];
    hp->size--;
    if (hp->size > 0) {
        hp->items[0] = hp->items[hp->size];
        heap_sift_down(hp, 0);
    }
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
 * shaped like the grid), the search also stops at the first expanded cell whose target byte is nonzero. */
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
    if (targets_obj != Py_None) {
        Py_ssize_t tr, tc;
        if (get_grid(targets_obj, &tv, &tr, &tc, 0) < 0) {
            PyBuffer_Release(&gv);
            return NULL;
        }
        have_targets = 1;
        if (tr != rows || tc != cols) {
            PyErr_SetString(PyExc_ValueError, "targets must have the grid's shape");
            goto fail_buffers;
        }
        targets = (const uint8_t *)tv.buf;
    }
    Py_ssize_t n = rows * cols;
    if (start < 0 || start >= n || goal < 0 || goal >= n) {
        PyErr_SetString(PyExc_IndexError, "start or goal cell index outside the grid");
        goto fail_buffers;
    }
    double *g = NULL;
    int32_t *parent = NULL;
    Heap hp = {NULL, NULL, 0};
    g = (double *)PyMem_RawMalloc(sizeof(double) * (size_t)n);
    parent = (int32_t *)PyMem_RawMalloc(sizeof(int32_t) * (size_t)n);
    hp.pos = (int32_t *)PyMem_RawMalloc(sizeof(int32_t) * (size_t)n);
    /* with decrease-key every cell is in the heap at most once */
    hp.items = (HeapItem *)PyMem_RawMalloc(sizeof(HeapItem) * (size_t)n);
    if (!g || !parent || !hp.pos || !hp.items) {
        PyErr_NoMemory();
        goto fail_alloc;
    }
    memset(hp.pos, 0xff, sizeof(int32_t) * (size_t)n); /* -1 */

    Py_ssize_t gr = goal / cols, gc = goal % cols;
    Py_ssize_t expansions = 0;
    int status = 1;
    Py_ssize_t end = -1;
    Py_BEGIN_ALLOW_THREADS
    g[start] = 0.0;
    parent[start] = -1;
    double h0 = octile(start / cols, start % cols, gr, gc);
    hp.items[0].f = h0;
    hp.items[0].h = h0;
    hp.items[0].idx = (int32_t)start;
    hp.pos[start] = 0;
    hp.size = 1;
    while (hp.size > 0) {
        HeapItem cur = heap_pop(&hp);
        Py_ssize_t u = cur.idx;
        hp.pos[u] = -2;
        if (u == goal || (targets && targets[u])) {
            status = 0;
            end = u;
            break;
        }
        if (max_exp >= 0 && expansions >= max_exp) {
            status = 2;
            break;
        }
        expansions++;
        Py_ssize_t r = u / cols, c = u % cols;
        double gu = g[u];
        for (int k = 0; k < 8; k++) {
            Py_ssize_t nr = r + DR[k], nc = c + DC[k];
            if (nr < 0 || nr >= rows || nc < 0 || nc >= cols) continue;
            Py_ssize_t v = nr * cols + nc;
            if (blocked[v] || hp.pos[v] == -2) continue;
            double step = 1.0;
            if (k >= 4) {
                if (blocked[r * cols + nc] || blocked[nr * cols + c]) continue; /* no corner cutting */
                step = SQRT2;
            }
            double gv_new = gu + step;
            int32_t p = hp.pos[v];
            if (p >= 0 && gv_new >= g[v]) continue;
            g[v] = gv_new;
            parent[v] = (int32_t)u;
            if (p >= 0) {
                hp.items[p].f = gv_new + hp.items[p].h;
                heap_sift_up(&hp, p);
            } else {
                double hv = octile(nr, nc, gr, gc);
                Py_ssize_t k2 = hp.size++;
                hp.items[k2].f = gv_new + hv;
                hp.items[k2].h = hv;
                hp.items[k2].idx = (int32_t)v;
                heap_sift_up(&hp, k2);
            }
        }
    }
    Py_END_ALLOW_THREADS

    PyObject *path_bytes;
    double cost = 0.0;
    if (status == 0) {
        Py_ssize_t len = 0;
        for (Py_ssize_t v = end; v != -1; v = parent[v]) len++;
        path_bytes = PyBytes_FromStringAndSize(NULL, len * (Py_ssize_t)sizeof(int32_t));
        if (!path_bytes) goto fail_alloc;
        int32_t *out = (int32_t *)PyBytes_AS_STRING(path_bytes);
        Py_ssize_t k = len - 1;
        for (Py_ssize_t v = end; v != -1; v = parent[v]) out[k--] = (int32_t)v;
        cost = g[end];
    } else {
        path_bytes = PyBytes_FromStringAndSize(NULL, 0);
        if (!path_bytes) goto fail_alloc;
    }
    PyMem_RawFree(g);
    PyMem_RawFree(parent);
    PyMem_RawFree(hp.pos);
    PyMem_RawFree(hp.items);
    PyBuffer_Release(&gv);
    if (have_targets) PyBuffer_Release(&tv);
    return Py_BuildValue("iNdn", status, path_bytes, cost, expansions);

fail_alloc:
    PyMem_RawFree(g);
    PyMem_RawFree(parent);
    PyMem_RawFree(hp.pos);
    PyMem_RawFree(hp.items);
fail_buffers:
    PyBuffer_Release(&gv);
    if (have_targets) PyBuffer_Release(&tv);
    return NULL;
}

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
