/* Optional compiled kernel of companion/solve/segment.py: the per-hop sums of the segment
 * statistics (its numpy reference, segment._hop_sums_numpy, is beside it and tested equal bit for
 * bit in tests/test_segment_kernel.py).
 *
 * hop_sums(buf, rise, fall, hops, var_from) for float64 buf (rows, 6) C-contiguous and float64
 * rise, fall (b,): per hop j < hops (rows j b .. j b + b - 1) and column c, the plain sum
 * S = x_0 + x_1 + ..., the weighted sums R = rise_0 x_0 + rise_1 x_1 + ... and F (fall), added
 * strictly in row order starting from 0.0 (the add's identity: a sum of -0.0 is +0.0), as
 * numpy's reduction over axis 0 of a C-contiguous (b, hops, 6) array adds them; and for hops j >= var_from the variance V = sum (x_i - S / b)^2 / b
 * in the same order (numpy's var: the mean, the squared deviations, their sum, over b). Products
 * and sums are separate roundings (no fused multiply-add: numpy's are separate ufuncs).
 * Returns a bytearray of (hops, 4, 6) float64: S, R, F, V (V zero below var_from).
 * Plain C against the CPython C API (the buffer protocol, no numpy headers); the GIL is released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

static void hops_core(const double *x, const double *rise, const double *fall, Py_ssize_t b,
                      Py_ssize_t hops, Py_ssize_t var_from, double *out) {
    for (Py_ssize_t j = 0; j < hops; j++) {
        const double *h = x + j * b * 6;
        double s[6], r[6], f[6];
        for (int c = 0; c < 6; c++)
            s[c] = r[c] = f[c] = 0.0;
        for (Py_ssize_t i = 0; i < b; i++) {
            const double *row = h + i * 6;
            const double wr = rise[i], wf = fall[i];
            for (int c = 0; c < 6; c++) {
                const double v = row[c];
                const double pr = wr * v, pf = wf * v;
                s[c] += v;
                r[c] += pr;
                f[c] += pf;
            }
        }
        double *o = out + j * 24;
        memcpy(o, s, sizeof s);
        memcpy(o + 6, r, sizeof r);
        memcpy(o + 12, f, sizeof f);
        if (j < var_from) {
            memset(o + 18, 0, 6 * sizeof(double));
            continue;
        }
        double m[6], q[6];
        for (int c = 0; c < 6; c++) {
            m[c] = s[c] / (double)b;
            q[c] = 0.0;
        }
        for (Py_ssize_t i = 0; i < b; i++) {
            const double *row = h + i * 6;
            for (int c = 0; c < 6; c++) {
                const double d = row[c] - m[c];
                const double d2 = d * d;
                q[c] += d2;
            }
        }
        for (int c = 0; c < 6; c++)
            o[18 + c] = q[c] / (double)b;
    }
}

/* A C-contiguous float64 buffer of ndim dimensions: 0, or -1 with ValueError set. */
static int need_f64(const Py_buffer *v, int ndim, const char *what) {
    const char *fmt = v->format ? v->format : "B";
    if (fmt[0] == '<' || fmt[0] == '=' || fmt[0] == '@')
        fmt++;
    if (v->ndim != ndim || v->itemsize != 8 || strcmp(fmt, "d") != 0) {
        PyErr_Format(PyExc_ValueError, "hop_sums: %s must be a C-contiguous float64 array of %d dimensions",
                     what, ndim);
        return -1;
    }
    return 0;
}

static PyObject *hop_sums(PyObject *self, PyObject *args) {
    PyObject *xo, *ro, *fo;
    Py_ssize_t hops, var_from;
    if (!PyArg_ParseTuple(args, "OOOnn", &xo, &ro, &fo, &hops, &var_from))
        return NULL;
    Py_buffer x, r, f;
    int got = 0; /* buffers held: x, r, f in that order */
    PyObject *ret = NULL;
    if (PyObject_GetBuffer(xo, &x, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto done;
    got = 1;
    if (PyObject_GetBuffer(ro, &r, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto done;
    got = 2;
    if (PyObject_GetBuffer(fo, &f, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto done;
    got = 3;
    if (need_f64(&x, 2, "buf") < 0 || need_f64(&r, 1, "rise") < 0 || need_f64(&f, 1, "fall") < 0)
        goto done;
    const Py_ssize_t b = r.shape[0];
    if (x.shape[1] != 6 || f.shape[0] != b || b < 1 || hops < 0 || hops > x.shape[0] / b) {
        PyErr_SetString(PyExc_ValueError,
                        "hop_sums: need buf (rows, 6), rise and fall (b,) with b >= 1, 0 <= hops <= rows / b");
        goto done;
    }
    ret = PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)sizeof(double) * 24 * hops);
    if (ret == NULL)
        goto done;
    double *out = (double *)PyByteArray_AS_STRING(ret);
    Py_BEGIN_ALLOW_THREADS
    hops_core((const double *)x.buf, (const double *)r.buf, (const double *)f.buf, b, hops,
              var_from < 0 ? 0 : var_from, out);
    Py_END_ALLOW_THREADS
done:
    if (got >= 3)
        PyBuffer_Release(&f);
    if (got >= 2)
        PyBuffer_Release(&r);
    if (got >= 1)
        PyBuffer_Release(&x);
    return ret;
}

static PyMethodDef methods[] = {
    {"hop_sums", hop_sums, METH_VARARGS,
     "hop_sums(buf, rise, fall, hops, var_from) -> bytearray of (hops, 4, 6) float64: per hop of b = "
     "len(rise) rows of buf (rows, 6) float64, the sums of x, rise x, fall x in row order and, from "
     "hop var_from on, the variance (zero before)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "Compiled per-hop sums of the segment statistics.", -1, methods};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
