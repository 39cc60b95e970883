/* Optional compiled kernel of companion/stream/turn.py: the turn integrator's per-block rotation
 * vectors (its numpy reference, turn._theta_blocks_numpy, is beside it and tested equal bit for
 * bit in tests/test_turn.py).
 *
 * theta_blocks(omega, dt, start, blocks, block) for float64 omega (n, 3), any strides, and float64
 * dt (n,) C-contiguous: per block k < blocks (rows start + k block .. start + k block + block - 1)
 * and axis c, the sum of theta_i = omega_ic dt_i (each product rounded, then added: no fused
 * multiply-add, as numpy's separate multiply and add give it) in row order from 0.0, as the
 * in-order adds of turn.block_sums do. Returns a bytearray of (blocks, 3) float64.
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

static void theta_core(const char *w, Py_ssize_t w0, Py_ssize_t w1, const double *dt, Py_ssize_t start,
                       Py_ssize_t blocks, Py_ssize_t block, double *out) {
    for (Py_ssize_t k = 0; k < blocks; k++) {
        double a0 = 0.0, a1 = 0.0, a2 = 0.0;
        const Py_ssize_t i0 = start + k * block;
        for (Py_ssize_t i = i0; i < i0 + block; i++) {
            const char *row = w + i * w0;
            const double d = dt[i];
            const double p0 = *(const double *)row * d;
            const double p1 = *(const double *)(row + w1) * d;
            const double p2 = *(const double *)(row + 2 * w1) * d;
            a0 += p0;
            a1 += p1;
            a2 += p2;
        }
        out[3 * k] = a0;
        out[3 * k + 1] = a1;
        out[3 * k + 2] = a2;
    }
}

/* A float64 buffer of ndim dimensions: 0, or -1 with ValueError set. */
static int need_f64(const Py_buffer *v, int ndim, const char *what) {
    const char *fmt = v->format ? v->format : "B";
    if (fmt[0] == '<' || fmt[0] == '=' || fmt[0] == '@')
        fmt++;
    if (v->ndim != ndim || v->itemsize != 8 || strcmp(fmt, "d") != 0) {
        PyErr_Format(PyExc_ValueError, "theta_blocks: %s must be a float64 array of %d dimensions", what, ndim);
        return -1;
    }
    return 0;
}

static PyObject *theta_blocks(PyObject *self, PyObject *args) {
    PyObject *wo, *dto;
    Py_ssize_t start, blocks, block;
    if (!PyArg_ParseTuple(args, "OOnnn", &wo, &dto, &start, &blocks, &block))
        return NULL;
    Py_buffer w, dt;
    int got = 0; /* buffers held: w, dt in that order */
    PyObject *ret = NULL;
    if (PyObject_GetBuffer(wo, &w, PyBUF_RECORDS_RO) < 0)
        goto done;
    got = 1;
    if (PyObject_GetBuffer(dto, &dt, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0)
        goto done;
    got = 2;
    if (need_f64(&w, 2, "omega") < 0 || need_f64(&dt, 1, "dt") < 0)
        goto done;
    const Py_ssize_t n = w.shape[0];
    if (w.shape[1] != 3 || dt.shape[0] != n || block < 1 || blocks < 0 || start < 0 ||
        start > n || blocks > (n - start) / block) {
        PyErr_SetString(PyExc_ValueError, "theta_blocks: need omega (n, 3), dt (n,), block >= 1 and "
                                          "0 <= start, start + blocks block <= n");
        goto done;
    }
    ret = PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)sizeof(double) * 3 * blocks);
    if (ret == NULL)
        goto done;
    double *out = (double *)PyByteArray_AS_STRING(ret);
    Py_BEGIN_ALLOW_THREADS
    theta_core((const char *)w.buf, w.strides[0], w.strides[1], (const double *)dt.buf, start, blocks,
               block, out);
    Py_END_ALLOW_THREADS
done:
    if (got >= 2)
        PyBuffer_Release(&dt);
    if (got >= 1)
        PyBuffer_Release(&w);
    return ret;
}

static PyMethodDef methods[] = {
    {"theta_blocks", theta_blocks, METH_VARARGS,
     "theta_blocks(omega, dt, start, blocks, block) -> bytearray of (blocks, 3) float64: per block of "
     "`block` rows from row start, the in-order sums from 0.0 of omega * dt (omega (n, 3) float64, any "
     "strides; dt (n,) float64)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "Compiled per-block sums of the turn integrator.", -1, methods};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
