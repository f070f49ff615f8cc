/* PathTrack.locate_many (path_following.py), compiled: the points of a path at many arc lengths, or the body
 * centres one offset behind them. The numpy code's operations in its order, without fused multiply-adds (built
 * with -ffp-contract=off): the same bits (tests/unit/test_control.py compares the two). The agent calls it
 * several times a tick on arrays of 10-40 stations, where numpy's per-call overhead was most of the cost.
 *
 * locate(station, x0, y0, dx, dy, seg, cos_b, sin_b, stations, offset, out) -> None
 *     station (N,) the cumulative arc length of the path's N points; x0, y0, dx, dy, seg, cos_b, sin_b (N-1,)
 *     its segments (PathTrack.segments); stations (M,); out (M, 2) float64 filled with the points (offset 0)
 *     or with the points less offset times the segment's direction (the centres).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

#include "../../../shared/cbuf.h"

#define N_IN 9

static PyObject *locate(PyObject *self, PyObject *args) {
    PyObject *obj[N_IN], *out_obj;
    double offset;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOdO", &obj[0], &obj[1], &obj[2], &obj[3], &obj[4], &obj[5], &obj[6],
                          &obj[7], &obj[8], &offset, &out_obj))
        return NULL;
    static const char *names[N_IN] = {"station", "x0", "y0", "dx", "dy", "seg", "cos_b", "sin_b", "stations"};
    Py_buffer v[N_IN], ov;
    int got = 0, have_o = 0;
    PyObject *result = NULL;
    if (get_buf(obj[0], &v[0], -1, 'd', 0, "_track.locate", names[0]) < 0) return NULL;
    got = 1;
    Py_ssize_t n = v[0].len / 8;
    if (n < 2) {
        PyErr_SetString(PyExc_ValueError, "_track.locate: a path of two points or more");
        goto done;
    }
    for (; got < N_IN; got++)
        if (get_buf(obj[got], &v[got], got == 8 ? -1 : n - 1, 'd', 0, "_track.locate", names[got]) < 0) goto done;
    Py_ssize_t m = v[8].len / 8;
    if (get_buf(out_obj, &ov, 2 * m, 'd', 1, "_track.locate", "out") < 0) goto done;
    have_o = 1;
    {
        const double *st = (const double *)v[0].buf, *x0 = (const double *)v[1].buf, *y0 = (const double *)v[2].buf;
        const double *dx = (const double *)v[3].buf, *dy = (const double *)v[4].buf, *seg = (const double *)v[5].buf;
        const double *cb = (const double *)v[6].buf, *sb = (const double *)v[7].buf, *s_in = (const double *)v[8].buf;
        double *out = (double *)ov.buf;
        double last = st[n - 1];
        for (Py_ssize_t k = 0; k < m; k++) {
            double s = s_in[k];
            if (s < 0.0) s = 0.0; /* np.maximum(s, 0), then np.minimum(s, last): NaN stays NaN */
            if (s > last) s = last;
            /* np.searchsorted(st, s, side="right") - 1, clipped to the segments (NaN sorts last) */
            Py_ssize_t lo = 0, hi = n;
            while (lo < hi) {
                Py_ssize_t mid = lo + (hi - lo) / 2;
                if (s < st[mid]) hi = mid;
                else lo = mid + 1;
            }
            Py_ssize_t i = lo - 1;
            if (i > n - 2) i = n - 2;
            if (i < 0) i = 0;
            double t = (s - st[i]) / seg[i];
            double x = x0[i] + t * dx[i], y = y0[i] + t * dy[i];
            if (offset != 0.0) {
                x = x - offset * cb[i];
                y = y - offset * sb[i];
            }
            out[2 * k] = x;
            out[2 * k + 1] = y;
        }
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    for (int k = 0; k < got; k++) PyBuffer_Release(&v[k]);
    if (have_o) PyBuffer_Release(&ov);
    return result;
}

static PyMethodDef methods[] = {
    {"locate", locate, METH_VARARGS,
     "locate(station, x0, y0, dx, dy, seg, cos_b, sin_b, stations, offset, out) -> None"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_track",
                                    "PathTrack.locate_many, compiled (services/robot_agent/control/_track.c).", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__track(void) { return PyModule_Create(&module); }
