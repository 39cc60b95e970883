/* Optional compiled kernel of companion/solve/segment.py: the per-hop sums of the segment
 * statistics (its numpy reference, segment._hop_sums_numpy, is beside it and tested equal bit for
 * bit in tests/test_segment_kernel.py).
 *
 * hop_sums(old, w, f, ref, rise, fall, hops, var_from), all float64: the rows x are old (k, 6),
 * C-contiguous, then [w f] - ref (w, f (n, 3), any strides; each value w - ref, one rounding, as
 * numpy's subtract gives it); rise, fall (b,). Per hop j < hops (rows j b .. j b + b - 1) and
 * column c, the plain sum S = x_0 + x_1 + ..., the weighted sums R = rise_0 x_0 + rise_1 x_1 +
 * ... and F (fall), added strictly in row order starting from 0.0 (the add's identity: a sum of
 * -0.0 is +0.0), as numpy's reduction over axis 0 of a C-contiguous (b, hops, 6) array adds
 * them; and for hops j >= var_from the variance V = sum (x_i - S / b)^2 / b in the same order
 * (numpy's var: the mean, the squared deviations, their sum, over b). Products and sums are
 * separate roundings (no fused multiply-add: numpy's are separate ufuncs).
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

/* The rows [old; [w f] - ref]: old (n_old, 6) C-contiguous, w and f (n, 3) with any strides. */
typedef struct {
    const double *old;
    Py_ssize_t n_old;
    const char *w, *f;
    Py_ssize_t w0, w1, f0, f1; /* strides in bytes */
    double ref[6];
} Rows;

static inline void row_at(const Rows *s, Py_ssize_t i, double v[6]) {
    if (i < s->n_old) {
        memcpy(v, s->old + i * 6, 6 * sizeof(double));
        return;
    }
    const Py_ssize_t j = i - s->n_old;
    for (int c = 0; c < 3; c++) {
        v[c] = *(const double *)(s->w + j * s->w0 + c * s->w1) - s->ref[c];
        v[3 + c] = *(const double *)(s->f + j * s->f0 + c * s->f1) - s->ref[3 + c];
    }
}

static void hops_core(const Rows *x, const double *rise, const double *fall, Py_ssize_t b,
                      Py_ssize_t hops, Py_ssize_t var_from, double *out) {
    for (Py_ssize_t j = 0; j < hops; j++) {
        double s[6], r[6], f[6], v[6];
        for (int c = 0; c < 6; c++)
            s[c] = r[c] = f[c] = 0.0;
        for (Py_ssize_t i = 0; i < b; i++) {
            row_at(x, j * b + i, v);
            const double wr = rise[i], wf = fall[i];
            for (int c = 0; c < 6; c++) {
                const double pr = wr * v[c], pf = wf * v[c];
                s[c] += v[c];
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
            row_at(x, j * b + i, v);
            for (int c = 0; c < 6; c++) {
                const double d = v[c] - m[c];
                const double d2 = d * d;
                q[c] += d2;
            }
        }
        for (int c = 0; c < 6; c++)
            o[18 + c] = q[c] / (double)b;
    }
}

/* A float64 buffer of ndim dimensions (C-contiguous if asked for): 0, or -1 with ValueError. */
static int need_f64(const Py_buffer *v, int ndim, const char *what) {
    const char *fmt = v->format ? v->format : "B";
    if (fmt[0] == '<' || fmt[0] == '=' || fmt[0] == '@')
        fmt++;
    if (v->ndim != ndim || v->itemsize != 8 || strcmp(fmt, "d") != 0) {
        PyErr_Format(PyExc_ValueError, "hop_sums: %s must be a float64 array of %d dimensions", what, ndim);
        return -1;
    }
    return 0;
}

enum { B_OLD, B_W, B_F, B_REF, B_RISE, B_FALL, N_BUF };

static PyObject *hop_sums(PyObject *self, PyObject *args) {
    PyObject *obj[N_BUF];
    Py_ssize_t hops, var_from;
    if (!PyArg_ParseTuple(args, "OOOOOOnn", &obj[B_OLD], &obj[B_W], &obj[B_F], &obj[B_REF], &obj[B_RISE],
                          &obj[B_FALL], &hops, &var_from))
        return NULL;
    static const char *names[N_BUF] = {"old", "w", "f", "ref", "rise", "fall"};
    static const int ndims[N_BUF] = {2, 2, 2, 1, 1, 1};
    Py_buffer v[N_BUF];
    int got = 0; /* buffers held: v[0 .. got-1] */
    PyObject *ret = NULL;
    for (; got < N_BUF; got++) {
        /* w and f: any strides; the others C-contiguous */
        const int flags = (got == B_W || got == B_F) ? PyBUF_RECORDS_RO : PyBUF_C_CONTIGUOUS | PyBUF_FORMAT;
        if (PyObject_GetBuffer(obj[got], &v[got], flags) < 0)
            goto done;
        if (need_f64(&v[got], ndims[got], names[got]) < 0) {
            got++;
            goto done;
        }
    }
    const Py_ssize_t b = v[B_RISE].shape[0], n_old = v[B_OLD].shape[0], n = v[B_W].shape[0];
    if (v[B_OLD].shape[1] != 6 || v[B_W].shape[1] != 3 || v[B_F].shape[0] != n || v[B_F].shape[1] != 3 ||
        v[B_REF].shape[0] != 6 || v[B_FALL].shape[0] != b || b < 1 || hops < 0 || hops > (n_old + n) / b) {
        PyErr_SetString(PyExc_ValueError, "hop_sums: need old (k, 6), w and f (n, 3), ref (6,), rise and "
                                          "fall (b,) with b >= 1, 0 <= hops <= (k + n) / b");
        goto done;
    }
    Rows x = {(const double *)v[B_OLD].buf, n_old, (const char *)v[B_W].buf, (const char *)v[B_F].buf,
              v[B_W].strides[0], v[B_W].strides[1], v[B_F].strides[0], v[B_F].strides[1], {0}};
    memcpy(x.ref, v[B_REF].buf, 6 * sizeof(double));
    ret = PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)sizeof(double) * 24 * hops);
    if (ret == NULL)
        goto done;
    double *out = (double *)PyByteArray_AS_STRING(ret);
    Py_BEGIN_ALLOW_THREADS
    hops_core(&x, (const double *)v[B_RISE].buf, (const double *)v[B_FALL].buf, b, hops,
              var_from < 0 ? 0 : var_from, out);
    Py_END_ALLOW_THREADS
done:
    while (got > 0)
        PyBuffer_Release(&v[--got]);
    return ret;
}

static PyMethodDef methods[] = {
    {"hop_sums", hop_sums, METH_VARARGS,
     "hop_sums(old, w, f, ref, rise, fall, hops, var_from) -> bytearray of (hops, 4, 6) float64: per "
     "hop of b = len(rise) rows of [old; [w f] - ref] (float64: old (k, 6), w and f (n, 3) any "
     "strides, ref (6,)), the sums of x, rise x, fall x in row order and, from hop var_from on, the "
     "variance (zero before)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "Compiled per-hop sums of the segment statistics.", -1, methods};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
