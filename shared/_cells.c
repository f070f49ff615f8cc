/* Grid cells under a detector's footprint, compiled: the per-pose kernels of the coverage grid, the mine map and
 * an agent's swept record. Each does the operations of the numpy code it stands in for, in the same order and
 * without fused multiply-adds (built with -ffp-contract=off), so it gives the same cells and the same bits:
 * tests/unit/test_cells.py compares every kernel with its numpy reference.
 *
 * mark_segments(grid, counts, ox, oy, cell, segs, radius) -> cells newly set
 *     services/coordinator/coverage.py `mark_segments`: every cell whose centre is within `radius` of one of
 *     the segments (N, 4) is set in `grid` (bool, rows x cols); with `counts` (uint16, the same shape, or None)
 *     each cell that comes under the footprint along a segment (within radius of it, not of its start; none
 *     for a segment of no length) gets one more pass, once per segment.
 * miss_pass(logodds, yc, xc, i0, i1, j0, j1, x0, y0, x, y, r2, value) -> cells updated
 *     services/coordinator/fusion.py `MineMap.add_miss_pass`: `value` added to every cell of the box within
 *     r (r2 = r*r + eps) of (x, y) and not of (x0, y0).
 * credit_disc(credit, ra, rb, ca, cb, r0, c0, cell, bx, by, radius, allowance) -> None
 *     services/robot_agent/agent.py `_mark_swept`: credit[r, c] = max(credit, depth + allowance) for the cells
 *     of the box whose centre is at depth = radius - |((c - c0) cell + bx, (r - r0) cell + by)| >= 0.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "cbuf.h"

/* the numpy code's _seg_dist2 for one point and one segment */
static double seg_dist2(double px, double py, double ax, double ay, double bx, double by) {
    double ex = bx - ax, ey = by - ay;
    double l2 = ex * ex + ey * ey;
    double t = l2 > 0.0 ? ((px - ax) * ex + (py - ay) * ey) / l2 : 0.0;
    if (t < 0.0) t = 0.0;
    else if (t > 1.0) t = 1.0;
    double qx = px - (ax + t * ex);
    double qy = py - (ay + t * ey);
    return qx * qx + qy * qy;
}

static PyObject *mark_segments(PyObject *self, PyObject *args) {
    PyObject *grid_obj, *counts_obj, *seg_obj;
    double ox, oy, cell, radius;
    if (!PyArg_ParseTuple(args, "OOdddOd", &grid_obj, &counts_obj, &ox, &oy, &cell, &seg_obj, &radius)) return NULL;
    if (!(cell > 0.0 && isfinite(cell) && radius >= 0.0 && isfinite(radius) && isfinite(ox) && isfinite(oy))) {
        PyErr_Format(PyExc_ValueError, "_cells.mark_segments: expected a cell > 0, a radius >= 0 and an origin, "
                     "all finite; got cell %g, radius %g, origin (%g, %g)", cell, radius, ox, oy);
        return NULL;
    }
    Py_buffer gv, cv, sv;
    if (PyObject_GetBuffer(grid_obj, &gv, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_STRIDES) < 0) return NULL;
    if (gv.ndim != 2 || gv.itemsize != 1) {
        PyErr_SetString(PyExc_ValueError, "_cells.mark_segments: grid: expected a 2-d bool array");
        PyBuffer_Release(&gv);
        return NULL;
    }
    Py_ssize_t rows = gv.shape[0], cols = gv.shape[1];
    uint8_t *g = (uint8_t *)gv.buf;
    uint16_t *cnt = NULL;
    int have_c = 0;
    if (counts_obj != Py_None) {
        if (get_buf(counts_obj, &cv, rows * cols, 'H', 1, "_cells.mark_segments", "counts") < 0) {
            PyBuffer_Release(&gv);
            return NULL;
        }
        have_c = 1;
        cnt = (uint16_t *)cv.buf;
    }
    if (get_buf(seg_obj, &sv, -1, 'd', 0, "_cells.mark_segments", "segments") < 0) {
        if (have_c) PyBuffer_Release(&cv);
        PyBuffer_Release(&gv);
        return NULL;
    }
    if (sv.len % 32 != 0) {
        PyErr_SetString(PyExc_ValueError, "_cells.mark_segments: segments: expected (N, 4) float64");
        PyBuffer_Release(&sv);
        if (have_c) PyBuffer_Release(&cv);
        PyBuffer_Release(&gv);
        return NULL;
    }
    const double *seg = (const double *)sv.buf;
    Py_ssize_t n = sv.len / 32;
    double piece = radius > cell ? radius : cell;
    double r2 = radius * radius + 1e-12;
    Py_ssize_t half = (Py_ssize_t)ceil((piece / 2 + radius) / cell) + 1;
    /* the numpy code cuts every segment by the t formula as soon as one needs cutting (the others' ends then
     * come out of s0 + t dx): the same here, for the same bits */
    int cut = 0;
    for (Py_ssize_t s = 0; s < n; s++) {
        const double *q = seg + 4 * s;
        double len = hypot(q[2] - q[0], q[3] - q[1]);
        if (isfinite(len) && ceil(len / piece) > 1.0) cut = 1;
    }
    /* a cell counted once per segment: `seen` over the box of the segment's stencils (one buffer, grown) */
    uint8_t *seen = NULL;
    size_t seen_cap = 0;
    long long total_new = 0;
    for (Py_ssize_t s = 0; s < n; s++) {
        const double *q = seg + 4 * s;
        double len = hypot(q[2] - q[0], q[3] - q[1]);
        double np_ = ceil(len / piece);
        long long n_pieces = isfinite(np_) && np_ > 1.0 ? (long long)np_ : 1;  /* (no cell for a non-finite one) */
        int moved = len > 1e-9;
        double sx = q[0], sy = q[1];
        double dx = q[2] - q[0], dy = q[3] - q[1];
        /* the box: every piece's midpoint cell lies within the ends' cells (one more for rounding), its
         * stencil `half` beyond */
        long long bj0 = 0, bi0 = 0, bw = 0, bh = 0;
        if (have_c && moved) {
            double fx0 = floor((fmin(q[0], q[2]) - ox) / cell), fx1 = floor((fmax(q[0], q[2]) - ox) / cell);
            double fy0 = floor((fmin(q[1], q[3]) - oy) / cell), fy1 = floor((fmax(q[1], q[3]) - oy) / cell);
            if (!(isfinite(fx0) && isfinite(fx1) && isfinite(fy0) && isfinite(fy1))) continue;
            bj0 = (long long)fx0 - half - 1;
            bi0 = (long long)fy0 - half - 1;
            bw = (long long)fx1 + half + 2 - bj0;
            bh = (long long)fy1 + half + 2 - bi0;
            size_t need = (size_t)(bw * bh);
            if (need > seen_cap) {
                uint8_t *grown = (uint8_t *)realloc(seen, need);
                if (grown == NULL) {
                    free(seen);
                    PyBuffer_Release(&sv);
                    PyBuffer_Release(&cv);
                    PyBuffer_Release(&gv);
                    return PyErr_NoMemory();
                }
                seen = grown;
                seen_cap = need;
            }
            memset(seen, 0, need);
        }
        for (long long k = 0; k < n_pieces; k++) {
            double ax, ay, bx, by;
            if (cut) {
                double t0 = (double)k / (double)n_pieces, t1 = (double)(k + 1) / (double)n_pieces;
                ax = q[0] + t0 * dx;
                ay = q[1] + t0 * dy;
                bx = q[0] + t1 * dx;
                by = q[1] + t1 * dy;
            } else {
                ax = q[0];
                ay = q[1];
                bx = q[2];
                by = q[3];
            }
            double mx = (ax + bx) / 2, my = (ay + by) / 2;
            double fj = floor((mx - ox) / cell), fi = floor((my - oy) / cell);
            if (!isfinite(fj) || !isfinite(fi)) continue;
            long long cj = (long long)fj, ci = (long long)fi;
            for (long long ii = ci - half; ii <= ci + half; ii++) {
                if (ii < 0 || ii >= rows) continue;
                double py = oy + ((double)ii + 0.5) * cell;
                for (long long jj = cj - half; jj <= cj + half; jj++) {
                    if (jj < 0 || jj >= cols) continue;
                    double px = ox + ((double)jj + 0.5) * cell;
                    if (!(seg_dist2(px, py, ax, ay, bx, by) <= r2)) continue;
                    Py_ssize_t idx = (Py_ssize_t)ii * cols + (Py_ssize_t)jj;
                    if (!g[idx]) {
                        g[idx] = 1;
                        total_new++;
                    }
                    if (have_c && moved) {
                        long long bi = ii - bi0, bj = jj - bj0;
                        if (bi < 0 || bj < 0 || bi >= bh || bj >= bw) {
                            PyErr_SetString(PyExc_RuntimeError, "_cells.mark_segments: a cell outside its box");
                            free(seen);
                            PyBuffer_Release(&sv);
                            PyBuffer_Release(&cv);
                            PyBuffer_Release(&gv);
                            return NULL;
                        }
                        uint8_t *mark = seen + bi * bw + bj;
                        double ex = px - sx, ey = py - sy;
                        if (!*mark && ex * ex + ey * ey > r2) {
                            *mark = 1;
                            cnt[idx] = (uint16_t)(cnt[idx] + 1);
                        }
                    }
                }
            }
        }
    }
    free(seen);
    PyBuffer_Release(&sv);
    if (have_c) PyBuffer_Release(&cv);
    PyBuffer_Release(&gv);
    return PyLong_FromLongLong(total_new);
}

static PyObject *miss_pass(PyObject *self, PyObject *args) {
    PyObject *l_obj, *yc_obj, *xc_obj;
    Py_ssize_t i0, i1, j0, j1;
    double x0, y0, x, y, r2, value;
    if (!PyArg_ParseTuple(args, "OOOnnnndddddd", &l_obj, &yc_obj, &xc_obj, &i0, &i1, &j0, &j1, &x0, &y0, &x, &y,
                          &r2, &value))
        return NULL;
    Py_buffer lv, yv, xv;
    if (PyObject_GetBuffer(l_obj, &lv, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_STRIDES | PyBUF_FORMAT) < 0)
        return NULL;
    if (lv.ndim != 2 || lv.itemsize != 8) {
        PyErr_SetString(PyExc_ValueError, "_cells.miss_pass: logodds: expected a 2-d float64 array");
        PyBuffer_Release(&lv);
        return NULL;
    }
    Py_ssize_t rows = lv.shape[0], cols = lv.shape[1];
    if (get_buf(yc_obj, &yv, rows, 'd', 0, "_cells.miss_pass", "yc") < 0) {
        PyBuffer_Release(&lv);
        return NULL;
    }
    if (get_buf(xc_obj, &xv, cols, 'd', 0, "_cells.miss_pass", "xc") < 0) {
        PyBuffer_Release(&yv);
        PyBuffer_Release(&lv);
        return NULL;
    }
    if (i0 < 0 || j0 < 0 || i1 > rows || j1 > cols) {
        PyErr_SetString(PyExc_ValueError, "_cells.miss_pass: box outside the grid");
        PyBuffer_Release(&xv);
        PyBuffer_Release(&yv);
        PyBuffer_Release(&lv);
        return NULL;
    }
    double *L = (double *)lv.buf;
    const double *yc = (const double *)yv.buf, *xc = (const double *)xv.buf;
    long long n = 0;
    for (Py_ssize_t i = i0; i < i1; i++) {
        double dy = yc[i] - y, dy0 = yc[i] - y0;
        double dyy = dy * dy, dyy0 = dy0 * dy0;
        for (Py_ssize_t j = j0; j < j1; j++) {
            double dx = xc[j] - x, dx0 = xc[j] - x0;
            if (dyy + dx * dx <= r2 && dyy0 + dx0 * dx0 > r2) {
                L[i * cols + j] += value;
                n++;
            }
        }
    }
    PyBuffer_Release(&xv);
    PyBuffer_Release(&yv);
    PyBuffer_Release(&lv);
    return PyLong_FromLongLong(n);
}

static PyObject *credit_disc(PyObject *self, PyObject *args) {
    PyObject *c_obj;
    Py_ssize_t ra, rb, ca, cb, r0, c0;
    double cell, bx, by, radius, allowance;
    if (!PyArg_ParseTuple(args, "Onnnnnnddddd", &c_obj, &ra, &rb, &ca, &cb, &r0, &c0, &cell, &bx, &by, &radius,
                          &allowance))
        return NULL;
    Py_buffer cv;
    if (PyObject_GetBuffer(c_obj, &cv, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_STRIDES | PyBUF_FORMAT) < 0)
        return NULL;
    if (cv.ndim != 2 || cv.itemsize != 8) {
        PyErr_SetString(PyExc_ValueError, "_cells.credit_disc: credit: expected a 2-d float64 array");
        PyBuffer_Release(&cv);
        return NULL;
    }
    Py_ssize_t rows = cv.shape[0], cols = cv.shape[1];
    if (ra < 0 || ca < 0 || rb > rows || cb > cols) {
        PyErr_SetString(PyExc_ValueError, "_cells.credit_disc: box outside the grid");
        PyBuffer_Release(&cv);
        return NULL;
    }
    double *C = (double *)cv.buf;
    for (Py_ssize_t r = ra; r < rb; r++) {
        double dy = (double)(r - r0) * cell + by;
        for (Py_ssize_t c = ca; c < cb; c++) {
            double dx = (double)(c - c0) * cell + bx;
            double depth = radius - sqrt(dx * dx + dy * dy);
            if (depth >= 0.0) {
                double v = depth + allowance;
                if (v > C[r * cols + c]) C[r * cols + c] = v;
            }
        }
    }
    PyBuffer_Release(&cv);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"mark_segments", mark_segments, METH_VARARGS,
     "mark_segments(grid, counts, ox, oy, cell, segments, radius) -> cells newly set"},
    {"miss_pass", miss_pass, METH_VARARGS,
     "miss_pass(logodds, yc, xc, i0, i1, j0, j1, x0, y0, x, y, r2, value) -> cells updated"},
    {"credit_disc", credit_disc, METH_VARARGS,
     "credit_disc(credit, ra, rb, ca, cb, r0, c0, cell, bx, by, radius, allowance) -> None"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_cells",
                                    "Grid cells under a detector's footprint, compiled (shared/_cells.c).", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__cells(void) { return PyModule_Create(&module); }
