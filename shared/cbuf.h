/* The one helper the compiled kernels share (services/sim/_drive.c, shared/_cells.c,
 * services/robot_agent/control/_track.c): a C-contiguous buffer of `count` items (any number when count < 0) of
 * one kind, 'd' float64, 'q' int64 ('l' or 'q'), 'H' uint16 or 'B' one byte ('B' or '?'); on anything else a
 * ValueError that names the kernel (`where`) and the argument (`name`). */
#ifndef SWARM_CBUF_H
#define SWARM_CBUF_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

static int get_buf(PyObject *obj, Py_buffer *view, Py_ssize_t count, char kind, int writable, const char *where,
                   const char *name) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) return -1;
    const char *f = view->format ? view->format : "B";
    if (*f == '<' || *f == '=' || *f == '@') f++;
    int ok;
    if (kind == 'd') ok = f[0] == 'd' && view->itemsize == 8;
    else if (kind == 'q') ok = (f[0] == 'l' || f[0] == 'q') && view->itemsize == 8;
    else if (kind == 'H') ok = f[0] == 'H' && view->itemsize == 2;
    else ok = (f[0] == 'B' || f[0] == '?') && view->itemsize == 1;
    if (!ok || (count >= 0 && view->len != count * view->itemsize)) {
        PyErr_Format(PyExc_ValueError, "%s: %s: expected %zd items of kind %c, got format %s, %zd bytes", where, name,
                     count, kind, view->format ? view->format : "?", view->len);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

#endif
