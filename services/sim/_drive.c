/* The motor sub-steps of every robot's two wheels (services/sim/physics.py Drive), compiled.
 *
 * run(j0, j1, head, q, pid_due, state, params, substep_s, turns) advances sub-steps j0 .. j1-1 in place and
 * returns the new head of the delay line. It does the operations of the numpy code (Drive._substep_numpy,
 * Drive._run_pid_numpy, pid_step, pwm_counts), in the same order and without contraction into fused
 * multiply-adds (built with -ffp-contract=off), so it gives the same bits: tests/unit/test_sim_physics.py
 * compares the two. Only for the common case, which Drive checks: no wheel override, one dead time for every
 * robot, every robot's PID due on the same sub-steps.
 *
 * state: (setpoint, integral, error_prev, output, pwm, input, speed, angle, counts_at_pid, history, charge,
 *         current); (n, 2) float64 but counts_at_pid int64, history (n, 2, depth), charge and current (n,).
 * params: (counts_per_rad, meas_scale, kc, ti, td, period, pwm_max, dead_zone, pwm_to_pct, cy0, cu_old,
 *          cu_new, ay0, au_old, au_new, idle_current, motor_current), each (n,) float64.
 * turns: (j1 - j0, n, 2) float64, each wheel's turn (rad) on each sub-step.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

#include "../../shared/cbuf.h"

#define N_STATE 12
#define N_PARAMS 17
#define PERCENT 100.0

static const char *state_names[N_STATE] = {"setpoint", "integral", "error_prev", "output", "pwm", "input",
                                           "speed", "angle", "counts_at_pid", "history", "charge", "current"};
static const char *param_names[N_PARAMS] = {"counts_per_rad", "meas_scale", "kc", "ti", "td", "period",
                                            "pwm_max", "dead_zone", "pwm_to_pct", "cy0", "cu_old", "cu_new",
                                            "ay0", "au_old", "au_new", "idle_current", "motor_current"};

static double sign(double v) { return v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : v); }

static PyObject *run(PyObject *self, PyObject *args) {
    Py_ssize_t j0, j1, head, q;
    PyObject *due_obj, *state_obj, *params_obj, *turns_obj;
    double substep_s;
    if (!PyArg_ParseTuple(args, "nnnnOO!O!dO", &j0, &j1, &head, &q, &due_obj, &PyTuple_Type, &state_obj,
                          &PyTuple_Type, &params_obj, &substep_s, &turns_obj))
        return NULL;
    if (PyTuple_GET_SIZE(state_obj) != N_STATE || PyTuple_GET_SIZE(params_obj) != N_PARAMS) {
        PyErr_Format(PyExc_ValueError, "_drive.run: expected %d state arrays and %d parameters", N_STATE, N_PARAMS);
        return NULL;
    }
    Py_buffer sv[N_STATE], pv[N_PARAMS], dv, tv;
    int n_s = 0, n_p = 0, have_d = 0, have_t = 0;
    PyObject *result = NULL;
    /* n from the kc parameter, depth from the history (both checked again below) */
    Py_buffer probe;
    if (PyObject_GetBuffer(PyTuple_GET_ITEM(params_obj, 2), &probe, PyBUF_C_CONTIGUOUS) < 0) return NULL;
    Py_ssize_t n = probe.len / 8;
    PyBuffer_Release(&probe);
    if (PyObject_GetBuffer(PyTuple_GET_ITEM(state_obj, 9), &probe, PyBUF_C_CONTIGUOUS) < 0) return NULL;
    Py_ssize_t depth = n > 0 ? probe.len / (8 * 2 * n) : 1;
    PyBuffer_Release(&probe);
    if (depth < 1 || j0 < 0 || j1 < j0) {
        PyErr_SetString(PyExc_ValueError, "_drive.run: bad sub-step range or empty delay line");
        return NULL;
    }
    for (; n_s < N_STATE; n_s++) {
        Py_ssize_t count = n_s == 9 ? 2 * n * depth : (n_s >= 10 ? n : 2 * n);
        if (get_buf(PyTuple_GET_ITEM(state_obj, n_s), &sv[n_s], count, n_s == 8 ? 'q' : 'd', 1, "_drive.run",
                    state_names[n_s]) < 0)
            goto done;
    }
    for (; n_p < N_PARAMS; n_p++)
        if (get_buf(PyTuple_GET_ITEM(params_obj, n_p), &pv[n_p], n, 'd', 0, "_drive.run", param_names[n_p]) < 0)
            goto done;
    if (PyObject_GetBuffer(due_obj, &dv, PyBUF_C_CONTIGUOUS) < 0) goto done;
    have_d = 1;
    if (dv.len < j1) {
        PyErr_SetString(PyExc_ValueError, "_drive.run: pid_due is shorter than the sub-steps asked");
        goto done;
    }
    if (get_buf(turns_obj, &tv, (j1 - j0) * 2 * n, 'd', 1, "_drive.run", "turns") < 0) goto done;
    have_t = 1;

    double *setpoint = sv[0].buf, *integral = sv[1].buf, *error_prev = sv[2].buf, *output = sv[3].buf;
    double *pwm = sv[4].buf, *input = sv[5].buf, *speed = sv[6].buf, *angle = sv[7].buf;
    int64_t *counts_at_pid = sv[8].buf;
    double *history = sv[9].buf, *charge = sv[10].buf, *current = sv[11].buf;
    const double *counts_per_rad = pv[0].buf, *meas_scale = pv[1].buf, *kc = pv[2].buf, *ti = pv[3].buf;
    const double *td = pv[4].buf, *period = pv[5].buf, *pwm_max = pv[6].buf, *dead_zone = pv[7].buf;
    const double *pwm_to_pct = pv[8].buf, *cy0 = pv[9].buf, *cu_old = pv[10].buf, *cu_new = pv[11].buf;
    const double *ay0 = pv[12].buf, *au_old = pv[13].buf, *au_new = pv[14].buf;
    const double *idle_current = pv[15].buf, *motor_current = pv[16].buf;
    const unsigned char *due = dv.buf;
    double *turns = tv.buf;
    const double charge_step = substep_s / 3600.0;

    for (Py_ssize_t j = j0; j < j1; j++) {
        if (due[j]) {
            for (Py_ssize_t i = 0; i < n; i++) {
                for (int k = 0; k < 2; k++) {
                    Py_ssize_t w = 2 * i + k;
                    int64_t counts = (int64_t)floor(angle[w] * counts_per_rad[i]);
                    double measured = (double)(counts - counts_at_pid[w]) * meas_scale[i];
                    double e = setpoint[w] - measured;
                    double deriv = (e - error_prev[w]) / period[i];
                    double i_new = integral[w] + period[i] * e;
                    double raw = kc[i] * (e + i_new / ti[i] + td[i] * deriv);
                    if (fabs(raw) > PERCENT && sign(raw) == sign(e)) {
                        i_new = integral[w];
                        raw = kc[i] * (e + i_new / ti[i] + td[i] * deriv);
                    }
                    double out = raw < -PERCENT ? -PERCENT : (raw > PERCENT ? PERCENT : raw);
                    output[w] = out;
                    integral[w] = i_new;
                    error_prev[w] = e;
                    counts_at_pid[w] = counts;
                    double p = rint(out * (pwm_max[i] / PERCENT));
                    if (fabs(p) < dead_zone[i]) p = 0.0;
                    pwm[w] = p;
                    input[w] = p * pwm_to_pct[i];
                }
                double frac = (fabs(pwm[2 * i]) + fabs(pwm[2 * i + 1])) / pwm_max[i];
                current[i] = idle_current[i] + motor_current[i] * frac;
            }
        }
        head = (head + 1) % depth;
        Py_ssize_t h_old = ((head - q - 1) % depth + depth) % depth;
        Py_ssize_t h_new = ((head - q) % depth + depth) % depth;
        double *turn_row = turns + (j - j0) * 2 * n;
        for (Py_ssize_t i = 0; i < n; i++) {
            for (int k = 0; k < 2; k++) {
                Py_ssize_t w = 2 * i + k;
                double *line = history + w * depth;
                line[head] = input[w];
                double u_old = line[h_old], u_new = line[h_new];
                double y0 = speed[w];
                double turn = ay0[i] * y0 + au_old[i] * u_old + au_new[i] * u_new;
                double y = cy0[i] * y0 + cu_old[i] * u_old + cu_new[i] * u_new;
                speed[w] = y;
                angle[w] = angle[w] + turn;
                turn_row[w] = turn;
            }
            charge[i] = charge[i] + current[i] * charge_step;
        }
    }
    result = PyLong_FromSsize_t(head);
done:
    for (int k = 0; k < n_s; k++) PyBuffer_Release(&sv[k]);
    for (int k = 0; k < n_p; k++) PyBuffer_Release(&pv[k]);
    if (have_d) PyBuffer_Release(&dv);
    if (have_t) PyBuffer_Release(&tv);
    return result;
}

static PyMethodDef methods[] = {
    {"run", run, METH_VARARGS, "Advance motor sub-steps j0..j1-1 in place; returns the delay line's new head."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_drive",
                                    "The simulator's motor sub-steps, compiled (services/sim/physics.py).", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__drive(void) { return PyModule_Create(&module); }
